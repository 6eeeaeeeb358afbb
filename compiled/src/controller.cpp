#include "dvrk/controller.hpp"

namespace dvrk {

Controller make_controller(const RobotModel& robot) {
  Controller c;
  c.robot = robot;
  c.data = make_robot_data(robot);
  const int n = robot.nv;
  const TorqueLimits limits = make_torque_limits(robot.effort_limits);
  c.gravity.limits = c.joint_pd.limits = c.computed_torque.limits = limits;
  c.impedance.limits = c.pd_baseline.limits = limits;
  c.computed_torque.computed_torque = true;
  c.joint_pd.a = c.computed_torque.a = Vec::Zero(n);
  init_impedance(c.impedance, n);
  c.tau = Vec::Zero(n);
  c.joint_hold = Vec::Zero(n);
  return c;
}

void servo_cp(Controller& c, const Mat4& oMd) {
  c.trajectory = make_hold(oMd);
  c.has_trajectory = true;
  c.has_t0 = false;
}

namespace {

Trajectory make_trajectory(const TrajectorySpec& spec, const Mat4& start) {
  switch (spec.kind) {
    case TrajectoryKind::line:
      return make_line(start, spec.direction, spec.extent, spec.speed, spec.loops, spec.accel);
    case TrajectoryKind::circle:
      return make_circle_through(start, spec.radius, spec.normal, spec.speed, spec.loops,
                                 spec.accel);
    case TrajectoryKind::hold:
      break;
  }
  return make_hold(start);
}

}  // namespace

void update_controller(Controller& c, double t, const VecIn& q, const VecIn& v, double dt) {
  compute_terms(c.robot, c.data, q, v);  // checks the sizes
  const Terms& terms = c.data.terms;
  if (!c.has_trajectory) {
    c.trajectory = make_trajectory(c.trajectory_spec, c.has_target ? c.target.oMd : terms.oMee);
    c.has_trajectory = true;
    c.t0 = t;
    c.has_t0 = true;
  }
  if (!c.has_t0) {
    c.t0 = t;
    c.has_t0 = true;
  }
  evaluate_trajectory(c.trajectory, t - c.t0 - c.trajectory_delay, c.target);
  c.has_target = true;
  Vec& tau = c.tau;
  switch (c.mode) {
    case Mode::gravity:
      gravity_torque(c.gravity, terms, dt, tau);
      break;
    case Mode::joint_pd:
    case Mode::computed_torque:
      if (!c.has_joint_hold) {
        c.joint_hold = q;
        c.has_joint_hold = true;
      }
      joint_torque(c.mode == Mode::joint_pd ? c.joint_pd : c.computed_torque, terms, q, v,
                   c.joint_hold, dt, tau);
      break;
    case Mode::impedance:
      impedance_torque(c.impedance, terms, q, v, c.target,
                       c.use_measured_wrench && c.has_F_ext ? &c.F_ext : nullptr, dt, tau);
      break;
    case Mode::pd_baseline:
      pd_baseline_torque(c.pd_baseline, terms, v, c.target, dt, tau);
      break;
  }
  if (c.has_servo_cf) tau.noalias() += terms.J.transpose() * c.servo_cf;
}

}  // namespace dvrk
