// The robot terms of one control period (FK, Jacobian, g, M, C v, Jdot v) for a robot's
// actuated joints, from the same kinematic tree the Python reference builds
// (dvrk_impedance.model.loops.tree_model), with the closed loops handled by coupling:
// q_full = P q + c for a parallelogram (affine), a Gauss-Newton solve of the passive joints
// otherwise (dvrk_impedance.model.loops.Closure.coupling). Pinocchio stays inside
// robot_terms.cpp: one translation unit for its templates.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace dvrk {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;
using Mat4 = Eigen::Matrix4d;
using Vec3 = Eigen::Vector3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
// An input vector: a Vec or a view of the caller's array (the binding's numpy data), no copy.
using VecIn = Eigen::Ref<const Vec>;

enum class Coupling { serial, affine, solved };

// One movable joint of the tree, in Pinocchio's order: parent joint id (0: the base),
// revolute or prismatic about `axis` (unit, joint frame), the joint frame in the parent's
// (4x4), the body inertia it carries (mass [kg], centre of mass [m] and rotational inertia
// about it [kg m^2], joint frame).
struct JointSpec {
  int parent = 0;
  bool prismatic = false;
  Vec3 axis = Vec3::UnitZ();
  Mat4 placement = Mat4::Identity();
  double mass = 0.0;
  Vec3 com = Vec3::Zero();
  Eigen::Matrix3d inertia = Eigen::Matrix3d::Zero();
  std::string name;
};

// A frame fixed on a joint: its placement (4x4) in the joint frame.
struct FrameSpec {
  int joint = 0;
  Mat4 placement = Mat4::Identity();
};

struct RobotSpec {
  std::vector<JointSpec> joints;
  Vec armature;                        // (nv_full,) rotor inertia [kg m^2 or kg]
  Vec3 gravity = Vec3(0, 0, -9.81);    // base frame [m/s^2]
  FrameSpec ee;                        // the end effector
  std::vector<std::pair<FrameSpec, FrameSpec>> loop_frames;  // the pivots of each closing loop
  Coupling coupling = Coupling::serial;
  Eigen::VectorXi ia, ip;              // actuated, passive indices in q_full
  Mat P;                               // (nq_full, n) affine coupling q_full = P q + c
  Vec c;                               // (nq_full,)
  Vec spring_k, spring_q_eq;           // (nq_full,) joint springs [N m/rad], equilibrium
  Vec q_full_start;                    // closed configuration the solve starts from
  Vec effort_limits;                   // (n,) [N m or N]
  std::string name;
};

// What one control period needs, for the n actuated joints. g: gravity (and springs)
// torque [N m]; M (n,n) inertia; h = C v + g; c = C v; oMee (4,4) tip pose, base frame;
// J (6,n) [linear; angular] at the tip, base axes; Jdot_v (6,), same frame.
struct Terms {
  Vec g, h, c;
  Mat M, J;
  Mat4 oMee = Mat4::Identity();
  Vec6 Jdot_v = Vec6::Zero();
};

struct RobotModelImpl;
struct RobotDataImpl;

// The model: built once, shared (read-only) by every data.
struct RobotModel {
  std::shared_ptr<const RobotModelImpl> impl;
  int nv = 0;       // actuated joints
  int nq_full = 0;  // movable tree joints
  Vec effort_limits;
  std::string name;
};

// The workspace of one user (controller, simulator, test): results of the last call.
struct RobotData {
  std::shared_ptr<RobotDataImpl> impl;
  Terms terms;
  Vec q_full;  // the tree configuration of the last call (loops closed)
};

RobotModel make_robot_model(const RobotSpec& spec);
RobotData make_robot_data(const RobotModel& model);

// All terms at (q, v) into data.terms. Throws std::runtime_error if a solved loop does not
// close (the reference raises the same).
void compute_terms(const RobotModel& model, RobotData& data, const VecIn& q, const VecIn& v);

// Gravity (and spring) torque at q into data.terms.g.
void compute_gravity(const RobotModel& model, RobotData& data, const VecIn& q);

// The tip's pose and Jacobian at q into data.terms.oMee and data.terms.J, nothing else (the
// inverse kinematics' iterations: Robot.forward_kinematics and Robot.jacobian).
void compute_kinematics(const RobotModel& model, RobotData& data, const VecIn& q);

}  // namespace dvrk
