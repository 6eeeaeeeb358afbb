// The /tf message of a run (dvrk_impedance.viz.tf.LinkFrames.cdr): every link's pose in its
// parent's frame from MuJoCo's body poses, written into the Python layout's CDR bytes (the
// frame names laid out once; per message the stamps and poses change), at the Recorder's rate.
#pragma once

#include <mujoco/mujoco.h>

#include <vector>

#include "dvrk/recording.hpp"

namespace dvrk {

struct LinkFrames {
  bool active = false;
  std::vector<int> body, parent;    // per link: MuJoCo body, parent link row (root: 0)
  std::vector<Vec3> offset;         // link frame origin in its body frame
  std::vector<std::uint8_t> bytes;  // the TFMessage's CDR bytes
  std::vector<std::pair<int, int>> offsets;  // per link: stamp, pose (7 doubles) offsets
  int channel = 0;
  std::uint32_t sequence = 0;
  long long period_ns = 10000000;
  long long next_ns = 0;  // the next one is due then
};

// Record the frames at t_ns if one is due (Recorder.record after its first call).
void record_link_frames(LinkFrames& frames, const mjData* d, long long t_ns, Recording& out);

}  // namespace dvrk
