#include "avc/app/can_signal.hpp"

#include <math.h>

namespace avc {

namespace {

bool bit_at(const uint8_t* data, uint32_t bit) { return (data[bit / 8u] >> (bit % 8u)) & 1u; }

}  // namespace

bool can_signal_raw(const avc_can_signal_t& s, const uint8_t* data, uint8_t dlc, int64_t* raw) {
    if (s.length < 1 || s.length > 32 || dlc > 8) return false;
    uint64_t value = 0;
    if (s.byte_order == AVC_CAN_INTEL) {
        const uint32_t last = static_cast<uint32_t>(s.start_bit) + s.length - 1u;
        if (last >= 8u * dlc) return false;
        for (uint32_t k = 0; k < s.length; ++k) value |= static_cast<uint64_t>(bit_at(data, s.start_bit + k)) << k;
    } else {
        // From the most significant bit down, walking the sawtooth.
        uint32_t bit = s.start_bit;
        for (uint32_t k = 0; k < s.length; ++k) {
            if (bit >= 8u * dlc) return false;
            value = (value << 1) | static_cast<uint64_t>(bit_at(data, bit));
            if (k + 1u == s.length) break;
            bit = (bit % 8u == 0u) ? bit + 15u : bit - 1u;
        }
    }
    if (s.is_signed && (value >> (s.length - 1u)) & 1u) {
        *raw = static_cast<int64_t>(value) - (static_cast<int64_t>(1) << s.length);
    } else {
        *raw = static_cast<int64_t>(value);
    }
    return true;
}

bool can_signal_value(const avc_can_signal_t& s, const uint8_t* data, uint8_t dlc, float* value) {
    int64_t raw = 0;
    if (!can_signal_raw(s, data, dlc, &raw)) return false;
    *value = static_cast<float>(static_cast<double>(raw) * static_cast<double>(s.scale) + static_cast<double>(s.offset));
    return true;
}

bool can_signal_valid(const avc_can_signal_t& s, const char** field) {
    auto bad = [field](const char* name) {
        *field = name;
        return false;
    };
    if (s.extended ? s.frame_id > 0x1FFFFFFFu : s.frame_id > 0x7FFu) return bad("frame_id");
    if (s.extended > 1) return bad("extended");
    if (s.dlc < 1 || s.dlc > 8) return bad("dlc");
    if (s.length < 1 || s.length > 32) return bad("length");
    if (s.start_bit >= 8u * s.dlc) return bad("start_bit");
    if (s.byte_order > AVC_CAN_INTEL) return bad("byte_order");
    if (s.is_signed > 1) return bad("is_signed");
    if (!(isfinite(s.scale) && s.scale != 0.0f && fabsf(s.scale) <= 1.0e6f)) return bad("scale");
    if (!(isfinite(s.offset) && fabsf(s.offset) <= 1.0e6f)) return bad("offset");
    // The whole signal must lie in the frame: decode a zero frame to find out.
    const uint8_t zeros[8] = {};
    int64_t raw = 0;
    if (!can_signal_raw(s, zeros, s.dlc, &raw)) return bad("start_bit");
    return true;
}

}  // namespace avc
