// One arm's control period (dvrk_impedance.control.core.Controller.update): the robot terms,
// the target from the trajectory, the active law, the servo_cf wrench. Configuration stays
// with the Python Controller, which validates every change and pushes the laws' state here.
#pragma once

#include "dvrk/laws.hpp"
#include "dvrk/trajectory.hpp"

namespace dvrk {

enum class Mode { gravity, joint_pd, computed_torque, impedance, pd_baseline };

// What a new trajectory is made of, from the current target (or the measured tip).
struct TrajectorySpec {
  TrajectoryKind kind = TrajectoryKind::hold;
  Vec3 direction = Vec3::UnitX(), normal = Vec3::UnitZ();
  double extent = 0.1, speed = 0.05, accel = 0.5, radius = 0.05;
  int loops = 1;
};

struct Controller {
  RobotModel robot;
  RobotData data;
  Mode mode = Mode::gravity;
  GravityLaw gravity;
  JointLaw joint_pd, computed_torque;
  ImpedanceLaw impedance;
  PDBaselineLaw pd_baseline;
  TrajectorySpec trajectory_spec;
  double trajectory_delay = 0.0;
  bool use_measured_wrench = false;
  // state
  bool has_trajectory = false;  // false: rebuilt from the current target at the next period
  Trajectory trajectory;
  bool has_t0 = false;
  double t0 = 0.0;
  bool has_target = false;
  CartesianTarget target;
  bool has_joint_hold = false;
  Vec joint_hold;
  bool has_F_ext = false;
  Vec6 F_ext = Vec6::Zero();  // the wrench on the robot (minus the measured one)
  bool has_servo_cf = false;
  Vec6 servo_cf = Vec6::Zero();
  Vec tau;
};

Controller make_controller(const RobotModel& robot);

// Hold a new desired pose (4x4, base frame) from the next period on (Controller.servo_cp).
void servo_cp(Controller& c, const Mat4& oMd);

// One period: tau (n,) [N m] for the state (q, v) at time t [s], period dt [s].
void update_controller(Controller& c, double t, const VecIn& q, const VecIn& v, double dt);

}  // namespace dvrk
