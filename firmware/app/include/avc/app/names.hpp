// Fixed-size name fields of the protocol and the log (file names, firmware, build).
#pragma once

#include <stddef.h>

namespace avc {

// Bounded copy that always terminates and zero-fills the rest (truncating, never overrunning).
inline void copy_name(char* dst, const char* src, size_t size) {
    size_t i = 0;
    for (; src != nullptr && i + 1 < size && src[i] != '\0'; ++i) dst[i] = src[i];
    for (; i < size; ++i) dst[i] = '\0';
}

}  // namespace avc
