// The simulated arm's period on MuJoCo's C API (sim_bridge.world.World.step and its
// measurements): the model and data are the Python World's own (mujoco.MjModel/MjData), so
// the Python and compiled steps act on one simulation. Pushes are applied at the tool tip
// as the reference does (xfrc at the distal body's COM plus the lever's moment).
#pragma once

#include <mujoco/mujoco.h>

#include <vector>

#include "dvrk/robot_terms.hpp"

namespace dvrk {

// Where the arm lives in the MuJoCo model (World's addresses), fixed at construction.
struct WorldLayout {
  const mjModel* m = nullptr;
  mjData* d = nullptr;
  int n_substeps = 1;
  long long period_ns = 1000000;
  int site = 0;      // the tool tip ("ee" site)
  int ee_body = 0;   // the body carrying it
  Eigen::VectorXi qadr, dadr, act;  // the actuated joints' qpos, qvel, actuator indices
  std::vector<int> object_bodies;   // scene objects
  std::vector<char> distal_geom;    // per geom: on the end-effector side
  bool can_touch = false;
  Eigen::Matrix3d R_wb = Eigen::Matrix3d::Identity();  // base pose in the world (welded)
  Vec3 p_wb = Vec3::Zero();
  Vec effort_limits;
};

// What the World keeps between periods (mirrored to and from the Python World).
struct WorldState {
  long long steps = 0;
  Vec6 wrench = Vec6::Zero();  // applied at the tip, base frame [N; N m]
  bool wrench_on = false;
  Vec3 force_w = Vec3::Zero(), torque_w = Vec3::Zero();  // the same, world axes
  bool has_cf = false;
  Vec6 cf_w = Vec6::Zero();  // contact wrench on the distal bodies, world axes, about the tip
};

// MuJoCo's profiler (mjData.timer) reads the clock around every stage of a step while
// mjcb_time is set, and the library sets it by default: nothing here reads those timers, so
// the compiled step turns them off, process-wide (4 % of an in-process period, in clock reads).
void disable_step_timers();

// Advance one control period; false if the state went non-finite or huge (no reset here:
// the caller resets and reports, as World.step does).
bool step_world(const WorldLayout& w, WorldState& s);

void set_applied_wrench(const WorldLayout& w, WorldState& s, const Vec6& wrench);

// Measurements, base frame: tip pose (4x4), tip twist [linear; angular], contact wrench,
// an object's pose; joint state (q, v, effort) of the actuated joints.
Mat4 measured_cp(const WorldLayout& w);
Vec6 measured_cv(const WorldLayout& w);
Vec6 measured_cf(const WorldLayout& w, const WorldState& s);
Mat4 object_pose(const WorldLayout& w, int k);
void measured_js(const WorldLayout& w, Vec& q, Vec& v, Vec& effort);

// Clamp tau to the effort limits and command it (World.set_effort after check_effort).
void set_effort(const WorldLayout& w, const Vec& tau);

}  // namespace dvrk
