// A signal out of a CAN frame's data, as a DBC file describes it (avc_can_signal_t):
// Intel (little endian, @1): the start bit is the signal's least significant bit, bits
// counted upwards within and across bytes (bit i = byte i / 8, bit i % 8).
// Motorola (big endian, @0): the start bit is the signal's most significant bit in the
// DBC's sawtooth numbering; the next lower bit is one lower in the same byte, or the top
// bit of the next byte.
#pragma once

#include <stdint.h>

#include "avc/protocol.h"

namespace avc {

// The raw bits (sign-extended when the signal is signed), or false when the signal does
// not fit in dlc bytes.
bool can_signal_raw(const avc_can_signal_t& s, const uint8_t* data, uint8_t dlc, int64_t* raw);

// raw x scale + offset.
bool can_signal_value(const avc_can_signal_t& s, const uint8_t* data, uint8_t dlc, float* value);

// Checks a layout: lengths, bit positions inside its frame, a finite non-zero scale.
bool can_signal_valid(const avc_can_signal_t& s, const char** field);

}  // namespace avc
