#include "dvrk/state_messages.hpp"

#include <mujoco/mujoco.h>

#include <algorithm>

namespace dvrk {

void record_pose(Recording& out, MessageTemplate& t, long long log_ns, long long stamp_ns,
                 const Mat4& T) {
  const Eigen::Matrix<double, 3, 3, Eigen::RowMajor> R = T.topLeftCorner<3, 3>();
  mjtNum quat[4];  // w, x, y, z
  mju_mat2Quat(quat, R.data());
  const double values[7] = {T(0, 3), T(1, 3), T(2, 3), quat[1], quat[2], quat[3], quat[0]};
  record_message(out, t, log_ns, stamp_ns, values, 7);
}

void record_state(const WorldLayout& w, const WorldState& s, StateTopics& topics, Recording& out,
                  long long t_ns, MeasuredState& state) {
  state.oMtip = measured_cp(w);
  record_pose(out, topics.measured_cp, t_ns, t_ns, state.oMtip);
  state.cv = measured_cv(w);
  record_message(out, topics.measured_cv, t_ns, t_ns, state.cv.data(), 6);
  state.cf = measured_cf(w, s);
  record_message(out, topics.measured_cf, t_ns, t_ns, state.cf.data(), 6);
  for (std::size_t k = 0; k < topics.objects.size(); ++k) {
    record_pose(out, topics.objects[k], t_ns, t_ns, object_pose(w, static_cast<int>(k)));
  }
  measured_js(w, state.q, state.v, state.effort);
  const auto n = state.q.size();
  std::vector<double>& js = state.joint_state;
  js.resize(3 * n);
  std::copy(state.q.data(), state.q.data() + n, js.begin());
  std::copy(state.v.data(), state.v.data() + n, js.begin() + n);
  std::copy(state.effort.data(), state.effort.data() + n, js.begin() + 2 * n);
  record_message(out, topics.measured_js, t_ns, t_ns, js.data(), static_cast<int>(3 * n));
}

}  // namespace dvrk
