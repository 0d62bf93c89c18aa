// IEEE 802.3 CRC-32 (reflected polynomial 0xEDB88320, initial and final XOR 0xFFFFFFFF):
// the value zlib.crc32 gives, so the host checks frames and log records with zlib.
// Table generated at compile time; 1 KB of flash, one lookup per byte.
#pragma once

#include <stddef.h>
#include <stdint.h>

namespace avc {

namespace detail {
struct Crc32Table {
    uint32_t entry[256];
};
constexpr Crc32Table make_crc32_table() {
    Crc32Table t{};
    for (uint32_t i = 0; i < 256; ++i) {
        uint32_t c = i;
        for (int k = 0; k < 8; ++k) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        t.entry[i] = c;
    }
    return t;
}
inline constexpr Crc32Table kCrc32Table = make_crc32_table();
}  // namespace detail

// Continue a CRC over more bytes: crc32_update(crc32_update(0, a), b) == crc32(a | b).
inline uint32_t crc32_update(uint32_t crc, const uint8_t* data, size_t size) {
    uint32_t c = ~crc;
    for (size_t i = 0; i < size; ++i) c = detail::kCrc32Table.entry[(c ^ data[i]) & 0xFFu] ^ (c >> 8);
    return ~c;
}

inline uint32_t crc32(const uint8_t* data, size_t size) { return crc32_update(0u, data, size); }

inline void put_le32(uint8_t* p, uint32_t v) {
    p[0] = static_cast<uint8_t>(v);
    p[1] = static_cast<uint8_t>(v >> 8);
    p[2] = static_cast<uint8_t>(v >> 16);
    p[3] = static_cast<uint8_t>(v >> 24);
}

inline uint32_t get_le32(const uint8_t* p) {
    return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) | (static_cast<uint32_t>(p[2]) << 16) |
           (static_cast<uint32_t>(p[3]) << 24);
}

}  // namespace avc
