// The LPSPI settings of this board's two buses, from the chips' data-sheet needs and the
// board's clock (board_config.h). Portable, so the native virtual board and the chip
// models run with exactly what the Teensy programs into CCR.
#pragma once

#include "avc/drivers/ad7928.hpp"
#include "avc/drivers/mcp4922.hpp"
#include "board_config.h"
#include "lpspi_timing.hpp"

namespace avc {
namespace board {

inline LpspiTiming adc_bus_timing() {
    return choose_lpspi_timing(kLpspiClockHz, Ad7928::kBusNeeds, kLpspiInputSetupNs);
}

inline LpspiTiming dac_bus_timing() {
    return choose_lpspi_timing(kLpspiClockHz, Mcp4922::kBusNeeds, kLpspiInputSetupNs);
}

}  // namespace board
}  // namespace avc
