// The simulator's state messages of one arm's period, recorded as dvrk-sim publishes them
// (measured_cp, measured_cv, spatial/measured_cf, the scene objects' measured_cp, measured_js
// last), and a pose as one message: shared by the in-process run (run.hpp) and the
// teleoperation run's two worlds (dvrk_impedance.experiments.teleop_recording).
#pragma once

#include <vector>

#include "dvrk/recording.hpp"
#include "dvrk/world.hpp"

namespace dvrk {

struct StateTopics {
  MessageTemplate measured_cp, measured_cv, measured_cf, measured_js;
  std::vector<MessageTemplate> objects;  // /sim/<object>/measured_cp
};

// What one period's state messages carried (the caller's answer is computed on it).
struct MeasuredState {
  Mat4 oMtip = Mat4::Identity();
  Vec6 cv = Vec6::Zero(), cf = Vec6::Zero();
  Vec q, v, effort;
  std::vector<double> joint_state;  // the measured_js runs, reused
};

// A pose message: (x, y, z, qx, qy, qz, qw) as conversions.fill_pose writes it.
void record_pose(Recording& out, MessageTemplate& t, long long log_ns, long long stamp_ns,
                 const Mat4& T);

void record_state(const WorldLayout& w, const WorldState& s, StateTopics& topics, Recording& out,
                  long long t_ns, MeasuredState& state);

}  // namespace dvrk
