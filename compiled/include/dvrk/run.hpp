// Control periods of world + controller in one call, recorded (the in-process engine's loop,
// dvrk_impedance.experiments.inprocess): per period the simulator's state messages, the
// controller's answer, the push schedule, one world step. No Python inside: the caller
// releases the GIL and takes the recording's records into its bag between calls.
#pragma once

#include "dvrk/controller.hpp"
#include "dvrk/link_frames.hpp"
#include "dvrk/recording.hpp"
#include "dvrk/state_messages.hpp"
#include "dvrk/world.hpp"

namespace dvrk {

// The controller's waypoints (control.targets.Waypoints): the target at one offset from
// the start until the tip is within `band` of it, then at the next.
struct Waypoints {
  bool active = false;
  std::vector<Vec3> offsets;
  double band = 0.0, delay = 0.0;
  long long left = 0;
  bool has_start = false, has_goal = false;
  Mat4 oMstart = Mat4::Identity();
  Vec3 goal = Vec3::Zero();
  long long k = 0;
};

struct Push {
  long long at_ns;
  Vec6 wrench;
};

// The templates of one arm's topics: its state, then the controller's answer and the pushes.
struct RunTopics {
  StateTopics state;
  MessageTemplate servo_jf, setpoint_cp, applied_wrench;
};

struct Run {
  RunTopics topics;
  std::vector<Push> pushes;  // sorted by time; consumed
  std::size_t next_push = 0;
  Waypoints waypoints;
  LinkFrames frames;  // /tf, once the caller has written the first
  long long end_ns = 0;
  double nominal_dt = 1e-3;  // the controller's period before the first measured one [s]
  bool state_written = false;  // the state of the period at the world's time is recorded
  bool has_last = false;
  long long last_ns = 0;
  Recording recording;
  MeasuredState measured;  // the state of the period being answered
};

enum class RunStatus { paused, done, unstable };

// Run periods until the end (done), an unstable step (unstable), or the state of the period
// at `pause_ns` or later has been recorded (paused: the caller records what is due then,
// applies parameter changes, and calls again to go on with that period's command).
RunStatus run_periods(const WorldLayout& w, WorldState& s, Controller& c, Run& run,
                      long long pause_ns);

}  // namespace dvrk
