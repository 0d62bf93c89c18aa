// The LPSPI settings of this board's two buses, from the chips' data-sheet needs and the
// board's clock (board_config.h). Portable, so the native virtual board and the chip
// models run with exactly what the Teensy programs into CCR.
#pragma once

#include "avc/drivers/ad7928.hpp"
#include "avc/drivers/mcp4922.hpp"
#include "board_config.h"
#include "lpspi_timing.hpp"
#include "pit_timing.hpp"

namespace avc {
namespace board {

inline LpspiTiming adc_bus_timing() {
    return choose_lpspi_timing(kLpspiClockHz, Ad7928::kBusNeeds, kLpspiInputSetupNs);
}

inline LpspiTiming dac_bus_timing() {
    return choose_lpspi_timing(kLpspiClockHz, Mcp4922::kBusNeeds, kLpspiInputSetupNs);
}

// What one sample keeps the polling buses busy: adc_channels AD7928 frames, the two
// MCP4922 words and the LDAC setup and pulse (the interrupt waits through all of it).
inline uint64_t sample_bus_time_ps(uint32_t adc_channels) {
    return adc_channels * hal::frame_period_ps(adc_bus_timing().frame) +
           2u * hal::frame_period_ps(dac_bus_timing().frame) +
           (Mcp4922::kLdacSetupNs + Mcp4922::kLdacPulseNs) * 1000u;
}

// CPU time of the sample path besides the controller: bias tracking of 8 sensors, the
// mailbox, the ring push. The emulated M7 runs 600 to 700 instructions for it (`avc bench
// m7`: isr minus controller and peer), 1.0 to 1.2 us at 600 MHz, one instruction per cycle;
// 1.5 us leaves room for the LPSPI register work the emulation's replay peer stands in for.
constexpr uint32_t kSamplePathCpuNs = 1500;

// The highest sample rate the board can run at all with the polling buses, before any
// controller's own time: above it every sample overruns its period.
inline double highest_sample_rate_hz(uint32_t adc_channels) {
    return 1.0e12 / static_cast<double>(sample_bus_time_ps(adc_channels) + kSamplePathCpuNs * 1000ull);
}

// Pipelined buses: the interrupt waits for no frame, but this sample's ADC burst, started
// after the latch and the collection of the previous one, must be off the wire before the
// next interrupt collects it. The start is bounded by the interrupt's entry, the LDAC
// latch and the reading of 8 FIFO words: 1 us allowed (under 0.4 us of it is the 110 ns
// LDAC low time and register access at the IPG bus; the rest is margin for a main-loop
// critical section delaying the interrupt).
constexpr uint32_t kPipelineStartNs = 1000;

inline double highest_pipelined_rate_hz(uint32_t adc_channels) {
    return 1.0e12 / static_cast<double>(adc_channels * hal::frame_period_ps(adc_bus_timing().frame) +
                                        kPipelineStartNs * 1000ull);
}

// The sample timer makes fs_hz exactly only when fs_hz is whole and pit_schedule (the
// board's own timer set-up) takes it; otherwise every figure in hertz would be slightly untrue.
inline bool pit_makes_rate(double fs_hz) {
    if (!(fs_hz >= 1.0) || fs_hz > static_cast<double>(kPitClockHz)) return false;
    const uint32_t rate = static_cast<uint32_t>(fs_hz);
    return static_cast<double>(rate) == fs_hz && pit_schedule(kPitClockHz, kPitClockHz, rate).ok;
}

// The fastest rate at most limit_hz that the PIT makes exactly (0 if none): the smallest
// whole count of its clock, at least kPitMinCounts, that divides it and whose period is no
// shorter than 1 / limit_hz.
inline uint32_t highest_pit_rate_hz(double limit_hz) {
    if (!(limit_hz >= 1.0)) return 0;
    uint32_t counts = static_cast<uint32_t>(static_cast<double>(kPitClockHz) / limit_hz);
    if (static_cast<double>(kPitClockHz) / counts > limit_hz) ++counts;
    if (counts < kPitMinCounts) counts = kPitMinCounts;
    while (counts <= kPitClockHz && kPitClockHz % counts != 0) ++counts;
    return counts <= kPitClockHz ? kPitClockHz / counts : 0;
}

// From queueing the two DAC words to the earliest LDAC fall: their frames and tLS.
inline uint64_t dac_queue_to_latch_ps() {
    return 2u * hal::frame_period_ps(dac_bus_timing().frame) + Mcp4922::kLdacSetupNs * 1000u;
}

}  // namespace board
}  // namespace avc
