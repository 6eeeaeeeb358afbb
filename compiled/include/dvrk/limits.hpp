// Gains and the output stage of every law (dvrk_impedance.control.limits): the first-order
// gain filter and the torque limits (rate limit, then effort clamp, then a finite check).
#pragma once

#include <stdexcept>
#include <string>

#include "dvrk/robot_terms.hpp"

namespace dvrk {

// dy/dt = (target - y) / time_constant, discretised exactly; `settled` skips the update.
struct GainFilter {
  Vec value, target;
  double time_constant = 0.0;
  bool settled = true;
  bool present = false;  // the law has this gain (the reference creates its filters lazily)
};

// Advance by dt [s]; snaps to the target once within 1e-9 (relative) of it.
void update_gain_filter(GainFilter& f, double dt);

// A non-finite torque: the caller must go to a safe state (the reference's FloatingPointError).
struct NonFiniteTorque : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct TorqueLimits {
  Vec high, low;   // effort bounds [N m or N]
  Vec max_rate;    // [N m/s]; empty: no rate limit
  Vec prev;        // the last torque sent
  bool has_prev = false;
};

TorqueLimits make_torque_limits(const Vec& effort_limits);

// Rate limit (if any), clamp, finite check, remember: tau (n,) in place.
void apply_torque_limits(TorqueLimits& limits, Vec& tau, double dt);

}  // namespace dvrk
