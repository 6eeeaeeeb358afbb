#include "dvrk/world.hpp"

#include <Eigen/Geometry>
#include <algorithm>

namespace dvrk {

namespace {
constexpr double kMaxValue = 1e10;  // World's MAX_VALUE: beyond it the state is "huge"

using RowMat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;

// The wrench the scene puts on the distal bodies, world axes, about the tip (World._contact_wrench).
bool contact_wrench(const WorldLayout& w, Vec6& total) {
  const mjModel* m = w.m;
  mjData* d = w.d;
  total.setZero();
  bool any = false;
  const Eigen::Map<const Vec3> tip(d->site_xpos + 3 * w.site);
  for (int i = 0; i < d->ncon; ++i) {
    const mjContact& c = d->contact[i];
    const bool t1 = w.distal_geom[c.geom[0]] != 0, t2 = w.distal_geom[c.geom[1]] != 0;
    if (!(t1 || t2)) continue;
    any = true;
    if (c.exclude || c.efc_address < 0) continue;
    mjtNum f[6];
    mj_contactForce(m, d, i, f);
    const Eigen::Map<const RowMat3> frame(c.frame);
    // mj_contactForce is the force of geom1 on geom2, in the contact frame.
    const double sign = t2 ? 1.0 : -1.0;
    const Vec3 force = sign * (frame.transpose() * Eigen::Map<const Vec3>(f));
    const Vec3 torque = sign * (frame.transpose() * Eigen::Map<const Vec3>(f + 3));
    total.head<3>() += force;
    total.tail<3>() += torque + (Eigen::Map<const Vec3>(c.pos) - tip).cross(force);
  }
  return any;
}
}  // namespace

void disable_step_timers() { mjcb_time = nullptr; }

bool step_world(const WorldLayout& w, WorldState& s) {
  const mjModel* m = w.m;
  mjData* d = w.d;
  const int last = w.n_substeps - 1;
  double* xfrc = d->xfrc_applied + 6 * w.ee_body;
  for (int k = 0; k < w.n_substeps; ++k) {
    if (s.wrench_on) {
      mjtNum lever[3], moment[3];
      mju_sub3(lever, d->site_xpos + 3 * w.site, d->xipos + 3 * w.ee_body);
      mju_cross(moment, lever, s.force_w.data());
      for (int i = 0; i < 3; ++i) {
        xfrc[i] = s.force_w[i];
        xfrc[3 + i] = s.torque_w[i] + moment[i];
      }
    }
    mj_step2(m, d);
    if (k == last) {
      // Contacts and their forces agree only here, before mj_step1 finds new ones.
      s.has_cf = w.can_touch && d->ncon && contact_wrench(w, s.cf_w);
    }
    mj_step1(m, d);
  }
  s.steps += 1;
  double sq = 0.0;
  for (int i = 0; i < m->nq; ++i) sq += d->qpos[i] * d->qpos[i];
  double sv = 0.0;
  for (int i = 0; i < m->nv; ++i) sv += d->qvel[i] * d->qvel[i];
  return sq + sv < kMaxValue * kMaxValue;
}

void set_applied_wrench(const WorldLayout& w, WorldState& s, const Vec6& wrench) {
  s.wrench = wrench;
  s.wrench_on = (wrench.array() != 0.0).any();
  s.force_w = w.R_wb * wrench.head<3>();
  s.torque_w = w.R_wb * wrench.tail<3>();
  if (!s.wrench_on) {
    for (int i = 0; i < 6; ++i) w.d->xfrc_applied[6 * w.ee_body + i] = 0.0;
  }
}

Mat4 measured_cp(const WorldLayout& w) {
  const mjData* d = w.d;
  Mat4 T = Mat4::Identity();
  const Eigen::Map<const RowMat3> R(d->site_xmat + 9 * w.site);
  T.topLeftCorner<3, 3>() = w.R_wb.transpose() * R;
  T.topRightCorner<3, 1>() =
      w.R_wb.transpose() * (Eigen::Map<const Vec3>(d->site_xpos + 3 * w.site) - w.p_wb);
  return T;
}

Vec6 measured_cv(const WorldLayout& w) {
  mjtNum v[6];
  mj_objectVelocity(w.m, w.d, mjOBJ_SITE, w.site, v, 0);
  Vec6 out;  // MuJoCo's order is [angular; linear]
  out.head<3>() = w.R_wb.transpose() * Eigen::Map<const Vec3>(v + 3);
  out.tail<3>() = w.R_wb.transpose() * Eigen::Map<const Vec3>(v);
  return out;
}

Vec6 measured_cf(const WorldLayout& w, const WorldState& s) {
  Vec6 out = Vec6::Zero();
  if (!s.has_cf) return out;
  out.head<3>() = w.R_wb.transpose() * s.cf_w.head<3>();
  out.tail<3>() = w.R_wb.transpose() * s.cf_w.tail<3>();
  return out;
}

Mat4 object_pose(const WorldLayout& w, int k) {
  const int b = w.object_bodies[k];
  Mat4 T = Mat4::Identity();
  T.topLeftCorner<3, 3>() = w.R_wb.transpose() * Eigen::Map<const RowMat3>(w.d->xmat + 9 * b);
  T.topRightCorner<3, 1>() = w.R_wb.transpose() * (Eigen::Map<const Vec3>(w.d->xpos + 3 * b) - w.p_wb);
  return T;
}

void measured_js(const WorldLayout& w, Vec& q, Vec& v, Vec& effort) {
  const int n = static_cast<int>(w.qadr.size());
  q.resize(n);
  v.resize(n);
  effort.resize(n);
  for (int i = 0; i < n; ++i) {
    q[i] = w.d->qpos[w.qadr[i]];
    v[i] = w.d->qvel[w.dadr[i]];
    effort[i] = w.d->actuator_force[w.act[i]];
  }
}

void set_effort(const WorldLayout& w, const Vec& tau) {
  for (int i = 0; i < tau.size(); ++i) {
    w.d->ctrl[w.act[i]] = std::min(std::max(tau[i], -w.effort_limits[i]), w.effort_limits[i]);
  }
}

}  // namespace dvrk
