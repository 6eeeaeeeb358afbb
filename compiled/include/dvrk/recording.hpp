// A period's messages as MCAP Message records (opcode 0x05) in one growing buffer, from CDR
// templates made by the Python CDR writer (dvrk_impedance.bags.cdr.Template): per message
// only the stamp and the float64 runs change. The Python bag writer takes the buffer's
// records into its chunks (BagWriter.write_records).
#pragma once

#include <cstdint>
#include <vector>

#include "dvrk/robot_terms.hpp"

namespace dvrk {

struct MessageTemplate {
  std::vector<std::uint8_t> bytes;  // CDR, encapsulation header included
  int stamp_offset = 4;  // builtin_interfaces/Time (int32 sec, uint32 nanosec); -1: none
  std::vector<std::pair<int, int>> runs;  // (byte offset, float64 count), in fill order
  int channel = 0;                  // MCAP channel id
  std::uint32_t sequence = 0;       // next sequence number
};

struct Recording {
  std::vector<std::uint8_t> records;  // MCAP Message records, back to back
  std::vector<int> channel;           // per record
  std::vector<long long> log_time;    // [ns]
  std::vector<long long> offset;      // of the record in `records`
  void clear() {
    records.clear();
    channel.clear();
    log_time.clear();
    offset.clear();
  }
};

// Append template `t` stamped `stamp_ns`, logged at `log_ns`, with its runs filled from
// `values` (the runs' counts in order, concatenated).
void record_message(Recording& out, MessageTemplate& t, long long log_ns, long long stamp_ns,
                    const double* values, int count);

}  // namespace dvrk
