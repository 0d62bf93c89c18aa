// Consistent Overhead Byte Stuffing (Cheshire and Baker, 1999): a frame without zero
// bytes, so 0x00 delimits frames and a receiver resynchronises at the next delimiter
// after any damage. The host uses the `cobs` package; the two meet in the tests.
#pragma once

#include <stddef.h>
#include <stdint.h>

namespace avc {

// Worst-case encoded size of n bytes (without the delimiter).
constexpr size_t cobs_max_encoded(size_t n) { return n + n / 254 + 1; }

// Encode in into out (capacity at least cobs_max_encoded(size)); returns bytes written.
// A block of 254 non-zero bytes that ends the input gets no empty block after it (the
// usual form, as the host's `cobs` package writes it).
inline size_t cobs_encode(const uint8_t* in, size_t size, uint8_t* out) {
    size_t code_at = 0;
    size_t w = 1;
    uint8_t code = 1;
    bool open_block = true;
    for (size_t i = 0; i < size; ++i) {
        if (in[i] != 0) {
            out[w++] = in[i];
            ++code;
        }
        if (in[i] == 0 || code == 0xFF) {
            out[code_at] = code;
            code = 1;
            code_at = w;
            open_block = in[i] == 0 || i + 1 < size;
            if (open_block) ++w;
        }
    }
    if (open_block) out[code_at] = code;
    return w;
}

// Decode one frame (without its delimiter). Returns the decoded size, or -1 when the
// input is not valid COBS (a zero byte, a code running past the end) or does not fit.
inline long cobs_decode(const uint8_t* in, size_t size, uint8_t* out, size_t capacity) {
    size_t r = 0;
    size_t w = 0;
    while (r < size) {
        const uint8_t code = in[r++];
        if (code == 0) return -1;
        if (r + code - 1 > size) return -1;
        for (uint8_t k = 1; k < code; ++k) {
            if (in[r] == 0 || w >= capacity) return -1;
            out[w++] = in[r++];
        }
        if (code != 0xFF && r < size) {
            if (w >= capacity) return -1;
            out[w++] = 0;
        }
    }
    return static_cast<long>(w);
}

}  // namespace avc
