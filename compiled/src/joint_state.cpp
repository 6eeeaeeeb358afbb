#include "dvrk/joint_state.hpp"

#include <cmath>
#include <cstring>

namespace dvrk {

namespace {

constexpr std::size_t kHeader = 4;   // CDR encapsulation; alignment counts from here
constexpr std::size_t kNames = 12;   // after the stamp: frame_id, then the name list

std::size_t align(std::size_t pos, std::size_t size) {
  const std::size_t rel = pos - kHeader;
  return kHeader + ((rel + size - 1) & ~(size - 1));
}

bool read_u32(const std::uint8_t* data, std::size_t size, std::size_t& pos, std::uint32_t& v) {
  pos = align(pos, 4);
  if (pos + 4 > size) {
    return false;
  }
  std::memcpy(&v, data + pos, 4);  // little-endian CDR, as every platform here
  pos += 4;
  return true;
}

bool skip_string(const std::uint8_t* data, std::size_t size, std::size_t& pos) {
  std::uint32_t length = 0;
  if (!read_u32(data, size, pos, length) || length > size - pos) {
    return false;
  }
  pos += length;
  return true;
}

}  // namespace

bool learn_joint_state(JointStateReader& r, const std::uint8_t* data, std::size_t size,
                       const Eigen::VectorXi& order) {
  std::size_t pos = kNames;
  std::uint32_t count = 0;
  if (size < kNames || !skip_string(data, size, pos) || !read_u32(data, size, pos, count)) {
    return false;
  }
  for (std::uint32_t k = 0; k < count; ++k) {
    if (!skip_string(data, size, pos)) {
      return false;
    }
  }
  r.prefix.assign(data + kNames, data + pos);
  r.order = order;
  return true;
}

bool read_joint_state(const JointStateReader& r, const std::uint8_t* data, std::size_t size,
                      JointStateRead& out) {
  const std::size_t end = kNames + r.prefix.size();
  if (r.prefix.empty() || size < end ||
      std::memcmp(data + kNames, r.prefix.data(), r.prefix.size()) != 0) {
    return false;
  }
  std::int32_t sec = 0;
  std::uint32_t nanosec = 0;
  std::memcpy(&sec, data + kHeader, 4);
  std::memcpy(&nanosec, data + kHeader + 4, 4);
  std::size_t pos = end;
  Vec* fields[3] = {&out.position, &out.velocity, &out.effort};
  for (int f = 0; f < 3; ++f) {
    std::uint32_t count = 0;
    if (!read_u32(data, size, pos, count)) {
      return false;
    }
    Vec& v = *fields[f];
    if (count == 0) {
      if (r.required[f]) {
        return false;
      }
      v.resize(0);
      continue;
    }
    pos = align(pos, 8);
    if (count != static_cast<std::uint32_t>(r.n) || pos + 8 * std::size_t(count) > size) {
      return false;
    }
    v.resize(r.n);
    for (int k = 0; k < r.n; ++k) {
      const int from = r.order.size() ? r.order[k] : k;
      if (from < 0 || from >= r.n) {
        return false;
      }
      double x = 0.0;
      std::memcpy(&x, data + pos + 8 * std::size_t(from), 8);
      if (!std::isfinite(x)) {
        return false;
      }
      v[k] = x;
    }
    pos += 8 * std::size_t(count);
  }
  if (r.effort_limit.size() && out.effort.size() &&
      (out.effort.array().abs() > r.effort_limit.array()).any()) {
    return false;
  }
  out.stamp_ns = static_cast<long long>(sec) * 1000000000LL + nanosec;
  return true;
}

}  // namespace dvrk
