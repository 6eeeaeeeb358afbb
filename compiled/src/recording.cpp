#include "dvrk/recording.hpp"

#include <cstring>
#include <stdexcept>

namespace dvrk {

namespace {
template <typename T>
void put(std::vector<std::uint8_t>& out, T value) {  // little endian, as MCAP and CDR LE
  const auto at = out.size();
  out.resize(at + sizeof(T));
  std::memcpy(out.data() + at, &value, sizeof(T));
}
}  // namespace

void record_message(Recording& out, MessageTemplate& t, long long log_ns, long long stamp_ns,
                    const double* values, int count) {
  int expected = 0;
  for (const auto& run : t.runs) expected += run.second;
  if (count != expected) throw std::invalid_argument("record_message: wrong number of values");
  const std::int32_t sec = static_cast<std::int32_t>(stamp_ns / 1000000000LL);
  const std::uint32_t nsec = static_cast<std::uint32_t>(stamp_ns % 1000000000LL);
  if (t.stamp_offset >= 0) {
    std::memcpy(t.bytes.data() + t.stamp_offset, &sec, 4);
    std::memcpy(t.bytes.data() + t.stamp_offset + 4, &nsec, 4);
  }
  for (const auto& [at, n] : t.runs) {
    std::memcpy(t.bytes.data() + at, values, 8 * n);
    values += n;
  }
  out.offset.push_back(static_cast<long long>(out.records.size()));
  out.channel.push_back(t.channel);
  out.log_time.push_back(log_ns);
  // Message: opcode, length, channel u16, sequence u32, log_time u64, publish_time u64, data
  put<std::uint8_t>(out.records, 0x05);
  put<std::uint64_t>(out.records, 2 + 4 + 8 + 8 + t.bytes.size());
  put<std::uint16_t>(out.records, static_cast<std::uint16_t>(t.channel));
  put<std::uint32_t>(out.records, t.sequence++);
  put<std::uint64_t>(out.records, static_cast<std::uint64_t>(log_ns));
  put<std::uint64_t>(out.records, static_cast<std::uint64_t>(log_ns));
  out.records.insert(out.records.end(), t.bytes.begin(), t.bytes.end());
}

}  // namespace dvrk
