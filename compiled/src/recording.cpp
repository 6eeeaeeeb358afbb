#include "dvrk/recording.hpp"

#include <cstring>
#include <stdexcept>

namespace dvrk {

namespace {
template <typename T>
std::uint8_t* put(std::uint8_t* at, T value) {  // little endian, as MCAP and CDR LE
  std::memcpy(at, &value, sizeof(T));
  return at + sizeof(T);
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
  // (one resize per record: growing it field by field zero-filled and copied it in pieces)
  const std::size_t length = 2 + 4 + 8 + 8 + t.bytes.size();
  const std::size_t start = out.records.size();
  out.records.resize(start + 1 + 8 + length);
  std::uint8_t* at = out.records.data() + start;
  at = put<std::uint8_t>(at, 0x05);
  at = put<std::uint64_t>(at, length);
  at = put<std::uint16_t>(at, static_cast<std::uint16_t>(t.channel));
  at = put<std::uint32_t>(at, t.sequence++);
  at = put<std::uint64_t>(at, static_cast<std::uint64_t>(log_ns));
  at = put<std::uint64_t>(at, static_cast<std::uint64_t>(log_ns));
  std::memcpy(at, t.bytes.data(), t.bytes.size());
}

}  // namespace dvrk
