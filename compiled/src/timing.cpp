#include "dvrk/timing.hpp"

#include <algorithm>
#include <chrono>
#include <vector>

namespace dvrk {

double time_controller_periods(Controller& c, const VecIn& q, const VecIn& v, int count) {
  using clock = std::chrono::steady_clock;
  std::vector<double> ns(std::max(count, 1));
  for (int k = 0; k < count; ++k) {
    const auto t0 = clock::now();
    update_controller(c, 1e-3 * k, q, v, 1e-3);
    ns[k] = std::chrono::duration<double, std::nano>(clock::now() - t0).count();
  }
  std::nth_element(ns.begin(), ns.begin() + ns.size() / 2, ns.end());
  return ns[ns.size() / 2];
}

}  // namespace dvrk
