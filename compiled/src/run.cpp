#include "dvrk/run.hpp"

#include <algorithm>

namespace dvrk {

namespace {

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

}  // namespace

RunStatus run_periods(const WorldLayout& w, WorldState& s, Controller& c, Run& run,
                      long long pause_ns) {
  MeasuredState& state = run.measured;
  for (;;) {
    const long long t_ns = s.steps * w.period_ns;
    if (!run.state_written) {
      record_state(w, s, run.topics.state, run.recording, t_ns, state);
      run.state_written = true;
      record_link_frames(run.frames, w.d, t_ns, run.recording);
      if (t_ns >= run.end_ns) return RunStatus::done;
      if (t_ns >= pause_ns) return RunStatus::paused;
    }  // else resumed after a pause: the state of this period as recorded
    // The controller node's answer, stamped like the state it answers.
    double dt = run.nominal_dt;
    if (run.has_last && t_ns > run.last_ns) dt = (t_ns - run.last_ns) * 1e-9;
    run.has_last = true;
    run.last_ns = t_ns;
    update_controller(c, t_ns * 1e-9, state.q, state.v, std::min(dt, 0.1));
    // The controller's waypoints (Controller._advance_waypoints): the tip of the state just
    // answered may turn the target, held from the next period on.
    if (run.waypoints.active) advance_waypoints(run.waypoints, t_ns * 1e-9, c.data.terms.oMee, c);
    record_message(run.recording, run.topics.servo_jf, t_ns, t_ns, c.tau.data(),
                   static_cast<int>(c.tau.size()));
    record_pose(run.recording, run.topics.setpoint_cp, t_ns, t_ns, c.target.oMd);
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
