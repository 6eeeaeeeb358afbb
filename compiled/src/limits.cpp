#include "dvrk/limits.hpp"

#include <cmath>
#include <sstream>

namespace dvrk {

void update_gain_filter(GainFilter& f, double dt) {
  if (f.settled) return;
  const double alpha = -std::expm1(-dt / f.time_constant);
  f.value += alpha * (f.target - f.value);
  const double gap = (f.target - f.value).cwiseAbs().maxCoeff();
  if (gap <= 1e-9 * (1.0 + f.target.cwiseAbs().maxCoeff())) {
    f.value = f.target;
    f.settled = true;
  }
}

TorqueLimits make_torque_limits(const Vec& effort_limits) {
  TorqueLimits out;
  out.high = effort_limits;
  out.low = -effort_limits;
  return out;
}

void apply_torque_limits(TorqueLimits& limits, Vec& tau, double dt) {
  const bool rate = limits.max_rate.size() > 0;
  if (rate && limits.has_prev) {
    // np.clip(tau, prev - step, prev + step): min(max(tau, low), high); step = max_rate dt
    // stays an expression (no allocation in the period).
    const auto step = limits.max_rate * dt;
    tau = tau.cwiseMax<Eigen::PropagateNaN>(limits.prev - step)
              .cwiseMin<Eigen::PropagateNaN>(limits.prev + step);
  }
  // NaN survives the clamp (as numpy's minimum/maximum) so that the check below sees it.
  tau = tau.cwiseMin<Eigen::PropagateNaN>(limits.high).cwiseMax<Eigen::PropagateNaN>(limits.low);
  if (!std::isfinite(tau.dot(tau))) {
    std::ostringstream msg;
    msg << "non-finite joint torque [" << tau.transpose() << "] (non-finite state/target?)";
    throw NonFiniteTorque(msg.str());
  }
  if (rate) {
    limits.prev = tau;
    limits.has_prev = true;
  }
}

}  // namespace dvrk
