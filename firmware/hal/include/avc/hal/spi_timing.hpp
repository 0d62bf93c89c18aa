// SPI bus timing in two halves: what a chip needs (from its data sheet, stated by its
// driver) and what a bus setting delivers (the board layer computes it from its divider
// registers; the native bus model realises the same setting in virtual time, and the
// chip models check it against their own data-sheet limits). Plain data, no heap.
#pragma once

#include <stdint.h>

namespace avc {
namespace hal {

// Requirements of one chip on its bus, in nanoseconds. Each driver fills these from the
// data-sheet parameters it cites; the board layer picks divider settings that meet all,
// adding its own input setup time to the two MISO entries.
struct SpiTimingNeeds {
    uint8_t mode;                          // SPI mode: CPOL << 1 | CPHA
    uint32_t min_sck_period_ns;            // the chip's maximum SCK frequency
    uint32_t min_sck_half_ns;              // SCK high and low times
    uint32_t miso_first_valid_ns;          // CS fall until the first bit is valid (0: write-only)
    uint32_t miso_access_ns;               // shifting edge until the next bit is valid (0: write-only)
    uint32_t min_cs_to_first_edge_ns;      // CS fall to the first SCK edge (MOSI setup, CS setup)
    uint32_t min_last_leading_to_cs_ns;    // the 16th leading SCK edge to CS rise
    uint32_t min_cs_high_ns;               // CS high between frames
    uint32_t min_idle_before_cs_ns;        // last SCK edge of a frame to the next CS fall
    uint32_t min_frame_period_ns;          // CS fall to the next CS fall (conversion throughput)
};

// One bus setting as it happens on the wires, in picoseconds (the LPSPI's functional
// clock period is not a whole number of nanoseconds).
struct SpiFrameTiming {
    uint8_t mode;
    uint32_t sck_period_ps;
    uint32_t sck_first_half_ps;      // from a leading edge to the trailing edge of the same clock
    uint32_t cs_to_first_edge_ps;    // CS fall to the first SCK edge
    uint32_t last_edge_to_cs_ps;     // last SCK edge to CS rise
    uint32_t min_cs_high_ps;         // CS rise to the next CS fall (at least)
};

// A 16-bit frame has 32 SCK edges; the last one comes 31 half periods after the first.
inline uint64_t frame_length_ps(const SpiFrameTiming& t) {
    return static_cast<uint64_t>(t.cs_to_first_edge_ps) + 15ull * t.sck_period_ps + t.sck_first_half_ps +
           t.last_edge_to_cs_ps;
}

// CS fall to the next CS fall of back-to-back frames.
inline uint64_t frame_period_ps(const SpiFrameTiming& t) { return frame_length_ps(t) + t.min_cs_high_ps; }

// How long a transfer may take before its bus is called stalled: twice its frames' time,
// plus 2 us for what may delay the polling (a higher-priority interrupt, a slow FIFO).
constexpr uint64_t kTransferSlackPs = 2000000;
inline uint64_t transfer_budget_ps(const SpiFrameTiming& t, uint32_t frames) {
    return kTransferSlackPs + 2u * frames * frame_period_ps(t);
}

}  // namespace hal
}  // namespace avc
