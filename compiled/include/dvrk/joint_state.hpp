// Reading a sensor_msgs/JointState's CDR bytes in the receiver's joint order: the
// controller's measured_js and the simulator's servo_jf, each period. A stream repeats its
// frame_id and joint names in every message, so their bytes are compared with the ones last
// learnt and the order found for them is reused. Anything else (new names, a field of another
// length, a non-finite value, an effort beyond its limit, bytes that are no JointState) is
// not read here: the caller's reference path (Python) reads it, says what is wrong, and
// teaches the reader the names it accepted.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "dvrk/robot_terms.hpp"

namespace dvrk {

struct JointStateReader {
  int n = 0;                         // the receiver's joints
  bool required[3] = {false, false, false};  // position, velocity, effort: absent, not read here
  std::vector<std::uint8_t> prefix;  // frame_id and name list, as learnt (empty: none yet)
  Eigen::VectorXi order;             // ours[k] = the message's [order[k]]; empty: as sent
  Vec effort_limit;                  // |effort| beyond it is not read here; empty: no bound
};

// One message in the receiver's order. A field the message leaves empty (and the receiver
// does not require) stays empty.
struct JointStateRead {
  long long stamp_ns = 0;
  Vec position, velocity, effort;
};

// Learn the prefix of `data` (a message the caller has accepted) with its order (empty: the
// message's values are in the receiver's order already).
// False if the bytes end before the names do.
bool learn_joint_state(JointStateReader& r, const std::uint8_t* data, std::size_t size,
                       const Eigen::VectorXi& order);

// True and `out` filled if `data` is a message of the learnt stream with every required
// field present, every present one n long, finite and within the effort limit; false
// otherwise (`out` is then not to be used).
bool read_joint_state(const JointStateReader& r, const std::uint8_t* data, std::size_t size,
                      JointStateRead& out);

}  // namespace dvrk
