#include "dvrk/trajectory.hpp"

#include <algorithm>
#include <cmath>

namespace dvrk {

namespace {

// Python's float floor division (t // leg), which the reference uses to find the leg.
double floor_div(double x, double y) {
  double mod = std::fmod(x, y);
  double div = (x - mod) / y;
  if (mod != 0.0 && ((y < 0) != (mod < 0))) div -= 1.0;
  if (div == 0.0) return std::copysign(0.0, x / y);
  double floordiv = std::floor(div);
  if (div - floordiv > 0.5) floordiv += 1.0;
  return floordiv;
}

Vec3 unit(const Vec3& v) { return v / v.norm(); }

// (s, s_dot, s_ddot) of the ramp at t.
void ramp(const SmoothProfile& p, double t, double& s, double& sd, double& sdd) {
  const double u = std::min(std::max(t / p.t_blend, 0.0), 1.0);
  const double V = p.peak_speed, Tb = p.t_blend;
  s = V * Tb * (std::pow(u, 3) - 0.5 * std::pow(u, 4));
  sd = V * (3 * u * u - 2 * std::pow(u, 3));
  sdd = V / Tb * 6 * u * (1 - u);
}

void evaluate_profile(const SmoothProfile& p, double t, double& s, double& sd, double& sdd) {
  if (t <= p.t_blend) {
    ramp(p, t, s, sd, sdd);
  } else if (t >= p.duration - p.t_blend) {
    ramp(p, p.duration - t, s, sd, sdd);
    s = p.length - s;
    sdd = -sdd;
  } else {
    const double V = p.peak_speed;
    s = 0.5 * V * p.t_blend + V * (t - p.t_blend);
    sd = V;
    sdd = 0.0;
  }
}

void set_target(const Eigen::Matrix3d& R, const Vec3& p, const Vec3& v, const Vec3& a,
                CartesianTarget& target) {
  target.oMd.setIdentity();
  target.oMd.topLeftCorner<3, 3>() = R;
  target.oMd.topRightCorner<3, 1>() = p;
  target.v_d.setZero();
  target.v_d.head<3>() = v;
  target.a_d.setZero();
  target.a_d.head<3>() = a;
}

}  // namespace

SmoothProfile make_smooth_profile(double length, double speed, double accel) {
  SmoothProfile p;
  p.length = length;
  p.accel = accel;
  speed = std::min(speed, std::sqrt(length * accel / 1.5));
  p.peak_speed = speed;
  p.t_blend = 1.5 * speed / accel;
  p.t_cruise = (length - speed * p.t_blend) / speed;
  p.duration = 2.0 * p.t_blend + std::max(p.t_cruise, 0.0);
  return p;
}

Trajectory make_hold(const Mat4& oMd) {
  Trajectory out;
  out.start = oMd;
  out.duration = INFINITY;
  return out;
}

Trajectory make_line(const Mat4& start, const Vec3& direction, double extent, double speed,
                     int loops, double accel) {
  Trajectory out;
  out.kind = TrajectoryKind::line;
  out.start = start;
  out.rotation = start.topLeftCorner<3, 3>();
  out.direction = unit(direction);
  out.extent = extent;
  out.loops = loops;
  out.profile = make_smooth_profile(extent, speed, accel);
  out.leg_duration = out.profile.duration;
  out.duration = 2 * loops * out.leg_duration;
  return out;
}

Trajectory make_circle_through(const Mat4& start, double radius, const Vec3& normal,
                               double speed, int loops, double accel) {
  Trajectory out;
  out.kind = TrajectoryKind::circle;
  Vec3 n = unit(normal);
  Eigen::Index k;
  n.cwiseAbs().minCoeff(&k);  // first of the smallest: np.argmin
  const Vec3 toward = Vec3::Unit(k);
  const Vec3 t = unit(toward - toward.dot(n) * n);
  out.centre = start.topRightCorner<3, 1>() + radius * t;
  out.radius = radius;
  n = unit(n);  // the constructor normalises again, as the reference does
  const Vec3 start_direction = -t;
  out.u = unit(start_direction - start_direction.dot(n) * n);
  out.w = n.cross(out.u);
  out.rotation = start.topLeftCorner<3, 3>();
  out.start = start;
  out.loops = loops;
  out.profile = make_smooth_profile(2 * M_PI * radius * loops, speed, accel);
  out.duration = out.profile.duration;
  return out;
}

void evaluate_trajectory(const Trajectory& tr, double t, CartesianTarget& target) {
  switch (tr.kind) {
    case TrajectoryKind::hold:
      target.oMd = tr.start;
      target.v_d.setZero();
      target.a_d.setZero();
      return;
    case TrajectoryKind::line: {
      t = std::min(std::max(t, 0.0), tr.duration);
      const int leg = std::min(static_cast<int>(floor_div(t, tr.leg_duration)), 2 * tr.loops - 1);
      double s, sd, sdd;
      evaluate_profile(tr.profile, t - leg * tr.leg_duration, s, sd, sdd);
      if (leg % 2) {
        s = tr.extent - s;
        sd = -sd;
        sdd = -sdd;
      }
      const Vec3& d = tr.direction;
      set_target(tr.rotation, tr.start.topRightCorner<3, 1>() + s * d, sd * d, sdd * d, target);
      return;
    }
    case TrajectoryKind::circle: {
      t = std::min(std::max(t, 0.0), tr.duration);
      double s, sd, sdd;
      evaluate_profile(tr.profile, t, s, sd, sdd);
      const double r = tr.radius;
      const double c = std::cos(s / r), sn = std::sin(s / r);
      const Vec3 radial = c * tr.u + sn * tr.w;
      const Vec3 tangent = -sn * tr.u + c * tr.w;
      set_target(tr.rotation, tr.centre + r * radial, sd * tangent,
                 sdd * tangent - (sd * sd / r) * radial, target);
      return;
    }
  }
}

}  // namespace dvrk
