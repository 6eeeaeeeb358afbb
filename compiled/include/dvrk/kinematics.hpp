// Damped least-squares inverse kinematics on the compiled robot terms, iteration for
// iteration sim_bridge.motion.inverse_kinematics (the reference): from q0 clipped to the
// limits, steps J^T (J J^T + damping^2 I)^-1 e on the pose error e = [p_d - p; log3(R_d R^T)],
// the largest joint change capped at `step`, the joints clipped to their limits, until the
// error is within the tolerances or the iterations run out.
#pragma once

#include "dvrk/robot_terms.hpp"

namespace dvrk {

struct IkSettings {
  int iterations = 100;
  double damping = 1e-3;                   // [m or rad]
  double tolerance_p = 1e-6, tolerance_r = 1e-5;  // [m, rad] converged
  double step = 0.2;                       // [rad or m] per iteration
};

// The joints and the residual (position [m], rotation [rad]) they leave; the caller judges
// whether that reaches the pose (motion.REACH_TOLERANCE).
struct IkResult {
  Vec q;
  double dp = 0.0, dr = 0.0;
};

IkResult inverse_kinematics(const RobotModel& model, RobotData& data, const Mat4& T_d,
                            const VecIn& q0, const VecIn& lower, const VecIn& upper,
                            const IkSettings& settings);

}  // namespace dvrk
