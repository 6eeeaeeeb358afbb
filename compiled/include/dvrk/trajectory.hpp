// Cartesian target generators (dvrk_impedance.control.trajectory): a hold, a back-and-forth
// line and a circle, rest to rest with smoothstep speed ramps, orientation held.
#pragma once

#include "dvrk/laws.hpp"

namespace dvrk {

// Rest-to-rest 1-D motion over `length` [m]: ramp up, cruise at `speed`, ramp down.
struct SmoothProfile {
  double length = 0, peak_speed = 0, accel = 0, t_blend = 0, t_cruise = 0, duration = 0;
};
SmoothProfile make_smooth_profile(double length, double speed, double accel);

enum class TrajectoryKind { hold, line, circle };

struct Trajectory {
  TrajectoryKind kind = TrajectoryKind::hold;
  Mat4 start = Mat4::Identity();   // hold: the pose; line: its start
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Vec3 direction = Vec3::UnitX();  // line
  double extent = 0.0;
  int loops = 1;
  double leg_duration = 0.0;
  Vec3 centre = Vec3::Zero(), u = Vec3::UnitX(), w = Vec3::UnitY();  // circle
  double radius = 0.0;
  SmoothProfile profile;
  double duration = 0.0;
};

Trajectory make_hold(const Mat4& oMd);
Trajectory make_line(const Mat4& start, const Vec3& direction, double extent, double speed,
                     int loops, double accel);
// A circle starting (and ending) at `start`, in the plane normal to `normal` (Circle.through).
Trajectory make_circle_through(const Mat4& start, double radius, const Vec3& normal,
                               double speed, int loops, double accel);

// The target at time t [s] since the start (held before 0 and after the end).
void evaluate_trajectory(const Trajectory& trajectory, double t, CartesianTarget& target);

}  // namespace dvrk
