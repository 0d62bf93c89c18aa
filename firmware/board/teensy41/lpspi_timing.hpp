// LPSPI divider settings from a chip's data-sheet needs (i.MX RT1060 reference manual,
// LPSPI chapter, CCR and TCR): in cycles of the functional clock after TCR PRESCALE,
//   SCK period            = SCKDIV + 2
//   PCS to first SCK edge = PCSSCK + 1
//   last SCK edge to PCS  = SCKPCS + 1
//   PCS negated (between frames, CONT = 0) = DBT + 2
// Each field is 8 bits. Every minimum gets kTimingMarginNs on top, so the data sheet's
// figures are met with margin on silicon, not exactly. Portable: no Teensyduino header,
// so the native tests and the chip models use the very settings the board programs.
#pragma once

#include <stdint.h>

#include "avc/hal/spi_timing.hpp"

namespace avc {
namespace board {

// Guard band added to every data-sheet minimum (pad delays, trace skew, clock jitter).
constexpr uint32_t kTimingMarginNs = 5;

struct LpspiTiming {
    bool ok;           // every need met within the register fields
    uint8_t prescale;  // TCR PRESCALE: the functional clock divided by 2^prescale
    uint8_t sckdiv;
    uint8_t pcssck;
    uint8_t sckpcs;
    uint8_t dbt;
    hal::SpiFrameTiming frame;  // what these settings put on the wires
};

// The settings (and their timing) for a chip's needs at a functional clock, given the
// MCU's input setup time for MISO.
LpspiTiming choose_lpspi_timing(uint32_t functional_clock_hz, const hal::SpiTimingNeeds& needs,
                                uint32_t input_setup_ns);

// The timing that given settings produce.
hal::SpiFrameTiming lpspi_frame_timing(uint32_t functional_clock_hz, uint8_t mode, uint8_t prescale, uint8_t sckdiv,
                                       uint8_t pcssck, uint8_t sckpcs, uint8_t dbt);

// CCR register value: SCKDIV 7..0, DBT 15..8, PCSSCK 23..16, SCKPCS 31..24.
constexpr uint32_t lpspi_ccr(const LpspiTiming& t) {
    return static_cast<uint32_t>(t.sckdiv) | (static_cast<uint32_t>(t.dbt) << 8) |
           (static_cast<uint32_t>(t.pcssck) << 16) | (static_cast<uint32_t>(t.sckpcs) << 24);
}

}  // namespace board
}  // namespace avc
