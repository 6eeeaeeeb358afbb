#include "dvrk/link_frames.hpp"

#include <algorithm>
#include <cstring>

namespace dvrk {

void record_link_frames(LinkFrames& f, const mjData* d, long long t_ns, Recording& out) {
  if (!f.active || t_ns < f.next_ns) return;
  f.next_ns += f.period_ns * std::max(1LL, (t_ns - f.next_ns) / f.period_ns + 1);
  const std::size_t n = f.body.size();
  std::vector<mjtNum> p(3 * n);
  mjtNum lever[3], inv[4], t[3], r[4];
  for (std::size_t k = 0; k < n; ++k) {
    mju_rotVecQuat(lever, f.offset[k].data(), d->xquat + 4 * f.body[k]);
    mju_add3(p.data() + 3 * k, d->xpos + 3 * f.body[k], lever);
  }
  const std::int32_t sec = static_cast<std::int32_t>(t_ns / 1000000000LL);
  const std::uint32_t nsec = static_cast<std::uint32_t>(t_ns % 1000000000LL);
  for (std::size_t k = 0; k < n; ++k) {
    double pose[7] = {0, 0, 0, 0, 0, 0, 1};  // the root link is the base frame
    if (k > 0) {
      const int parent = f.parent[k];
      mju_negQuat(inv, d->xquat + 4 * f.body[parent]);
      mju_sub3(lever, p.data() + 3 * k, p.data() + 3 * parent);
      mju_rotVecQuat(t, lever, inv);
      mju_mulQuat(r, inv, d->xquat + 4 * f.body[k]);
      mju_normalize4(r);
      pose[0] = t[0], pose[1] = t[1], pose[2] = t[2];
      pose[3] = r[1], pose[4] = r[2], pose[5] = r[3], pose[6] = r[0];
    }
    std::memcpy(f.bytes.data() + f.offsets[k].first, &sec, 4);
    std::memcpy(f.bytes.data() + f.offsets[k].first + 4, &nsec, 4);
    std::memcpy(f.bytes.data() + f.offsets[k].second, pose, sizeof(pose));
  }
  MessageTemplate message{f.bytes, 0, {}, f.channel, f.sequence};
  message.stamp_offset = -1;  // the stamps are in place already
  record_message(out, message, t_ns, t_ns, nullptr, 0);
  f.sequence = message.sequence;
}

}  // namespace dvrk
