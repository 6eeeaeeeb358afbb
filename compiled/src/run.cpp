#include "dvrk/run.hpp"

#include <mujoco/mujoco.h>

#include <algorithm>

namespace dvrk {

namespace {

// (x, y, z, qx, qy, qz, qw) of a pose, as conversions.fill_pose writes it.
void pose_values(const Mat4& T, double out[7]) {
  const Eigen::Matrix<double, 3, 3, Eigen::RowMajor> R = T.topLeftCorner<3, 3>();
  mjtNum quat[4];  // w, x, y, z
  mju_mat2Quat(quat, R.data());
  out[0] = T(0, 3);
  out[1] = T(1, 3);
  out[2] = T(2, 3);
  out[3] = quat[1];
  out[4] = quat[2];
  out[5] = quat[3];
  out[6] = quat[0];
}

void record_pose(Run& run, MessageTemplate& t, long long t_ns, const Mat4& T) {
  double values[7];
  pose_values(T, values);
  record_message(run.recording, t, t_ns, t_ns, values, 7);
}

void advance_waypoints(Waypoints& wp, double t, const Mat4& oMtip, Controller& c) {
  if (!wp.has_start) {
    wp.oMstart = oMtip;
    wp.has_start = true;
  }
  if (wp.left == 0 || t < wp.delay) return;
  if (wp.has_goal) {
    if ((oMtip.topRightCorner<3, 1>() - wp.goal).norm() > wp.band) return;
    wp.left -= 1;
    if (wp.left == 0) return;
  }
  const auto count = static_cast<long long>(wp.offsets.size());
  wp.goal = wp.oMstart.topRightCorner<3, 1>() + wp.offsets[wp.k % count];
  wp.has_goal = true;
  wp.k += 1;
  Mat4 oMd = wp.oMstart;
  oMd.topRightCorner<3, 1>() = wp.goal;
  servo_cp(c, oMd);
}

void record_state(const WorldLayout& w, const WorldState& s, Run& run, long long t_ns, Mat4& oMtip,
                  Vec& q, Vec& v, Vec& effort) {
  RunTopics& topics = run.topics;
  oMtip = measured_cp(w);
  record_pose(run, topics.measured_cp, t_ns, oMtip);
  const Vec6 cv = measured_cv(w);
  record_message(run.recording, topics.measured_cv, t_ns, t_ns, cv.data(), 6);
  const Vec6 cf = measured_cf(w, s);
  record_message(run.recording, topics.measured_cf, t_ns, t_ns, cf.data(), 6);
  for (std::size_t k = 0; k < topics.objects.size(); ++k) {
    record_pose(run, topics.objects[k], t_ns, object_pose(w, static_cast<int>(k)));
  }
  measured_js(w, q, v, effort);
  const int n = static_cast<int>(q.size());
  std::vector<double>& js = run.joint_state;
  js.resize(3 * n);
  std::copy(q.data(), q.data() + n, js.begin());
  std::copy(v.data(), v.data() + n, js.begin() + n);
  std::copy(effort.data(), effort.data() + n, js.begin() + 2 * n);
  record_message(run.recording, topics.measured_js, t_ns, t_ns, js.data(), 3 * n);
}

}  // namespace

RunStatus run_periods(const WorldLayout& w, WorldState& s, Controller& c, Run& run,
                      long long pause_ns) {
  Mat4 oMtip;
  Vec q, v, effort;
  for (;;) {
    const long long t_ns = s.steps * w.period_ns;
    if (!run.state_written) {
      record_state(w, s, run, t_ns, oMtip, q, v, effort);
      run.state_written = true;
      record_link_frames(run.frames, w.d, t_ns, run.recording);
      if (t_ns >= run.end_ns) return RunStatus::done;
      if (t_ns >= pause_ns) return RunStatus::paused;
    } else {  // resumed after a pause: the state of this period as recorded
      measured_js(w, q, v, effort);
    }
    // The controller node's answer, stamped like the state it answers.
    double dt = run.nominal_dt;
    if (run.has_last && t_ns > run.last_ns) dt = (t_ns - run.last_ns) * 1e-9;
    run.has_last = true;
    run.last_ns = t_ns;
    update_controller(c, t_ns * 1e-9, q, v, std::min(dt, 0.1));
    // The controller's waypoints (Controller._advance_waypoints): the tip of the state just
    // answered may turn the target, held from the next period on.
    if (run.waypoints.active) advance_waypoints(run.waypoints, t_ns * 1e-9, c.data.terms.oMee, c);
    record_message(run.recording, run.topics.servo_jf, t_ns, t_ns, c.tau.data(),
                   static_cast<int>(c.tau.size()));
    record_pose(run, run.topics.setpoint_cp, t_ns, c.target.oMd);
    // The simulator's step: due pushes, clamp, one control period.
    while (run.next_push < run.pushes.size() && run.pushes[run.next_push].at_ns <= t_ns) {
      const Push& push = run.pushes[run.next_push++];
      set_applied_wrench(w, s, push.wrench);
      record_message(run.recording, run.topics.applied_wrench, t_ns, push.at_ns,
                     push.wrench.data(), 6);
    }
    set_effort(w, c.tau);
    run.state_written = false;
    if (!step_world(w, s)) return RunStatus::unstable;
  }
}

}  // namespace dvrk
