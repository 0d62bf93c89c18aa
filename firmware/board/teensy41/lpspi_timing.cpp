#include "lpspi_timing.hpp"

namespace avc {
namespace board {

namespace {

// Whole clock cycles that last at least ns.
uint32_t cycles_at_least(uint32_t ns, uint32_t hz) {
    return static_cast<uint32_t>((static_cast<uint64_t>(ns) * hz + 999999999ull) / 1000000000ull);
}

// Cycles as picoseconds, to the nearest picosecond.
uint32_t cycles_ps(uint32_t cycles, uint32_t hz) {
    return static_cast<uint32_t>((static_cast<uint64_t>(cycles) * 1000000000000ull + hz / 2u) / hz);
}

uint32_t with_margin(uint32_t ns) { return ns > 0 ? ns + kTimingMarginNs : 0u; }

uint32_t max3(uint32_t a, uint32_t b, uint32_t c) {
    const uint32_t m = a > b ? a : b;
    return m > c ? m : c;
}

}  // namespace

hal::SpiFrameTiming lpspi_frame_timing(uint32_t functional_clock_hz, uint8_t mode, uint8_t prescale, uint8_t sckdiv,
                                       uint8_t pcssck, uint8_t sckpcs, uint8_t dbt) {
    const uint32_t hz = functional_clock_hz >> prescale;
    const uint32_t period = sckdiv + 2u;
    hal::SpiFrameTiming t{};
    t.mode = mode;
    t.sck_period_ps = cycles_ps(period, hz);
    t.sck_first_half_ps = cycles_ps(period / 2u, hz);  // even periods only (chosen so)
    t.cs_to_first_edge_ps = cycles_ps(pcssck + 1u, hz);
    t.last_edge_to_cs_ps = cycles_ps(sckpcs + 1u, hz);
    t.min_cs_high_ps = cycles_ps(dbt + 2u, hz);
    return t;
}

LpspiTiming choose_lpspi_timing(uint32_t functional_clock_hz, const hal::SpiTimingNeeds& n, uint32_t input_setup_ns) {
    LpspiTiming out{};
    for (uint8_t prescale = 0; prescale <= 7; ++prescale) {
        const uint32_t hz = functional_clock_hz >> prescale;
        // SCK: the chip's fastest clock, its high and low times, and MISO valid one period
        // after the shifting edge in time for the MCU's setup. Even, so both halves are equal.
        uint32_t period = max3(cycles_at_least(with_margin(n.min_sck_period_ns), hz),
                               2u * cycles_at_least(with_margin(n.min_sck_half_ns), hz),
                               n.miso_access_ns > 0 ? cycles_at_least(with_margin(n.miso_access_ns + input_setup_ns), hz)
                                                    : 2u);
        if (period < 2u) period = 2u;
        if (period & 1u) ++period;
        const uint32_t half = period / 2u;
        // CS fall to the first edge: CS setup, MOSI setup, and the first MISO bit valid.
        const uint32_t first_bit_ns = n.miso_first_valid_ns > 0 ? n.miso_first_valid_ns + input_setup_ns : 0u;
        uint32_t lead = cycles_at_least(
            with_margin(n.min_cs_to_first_edge_ns > first_bit_ns ? n.min_cs_to_first_edge_ns : first_bit_ns), hz);
        if (lead < 1u) lead = 1u;
        // The 16th leading edge is half a period before the last edge.
        const uint32_t after_leading = cycles_at_least(with_margin(n.min_last_leading_to_cs_ns), hz);
        const uint32_t tail = after_leading > half ? after_leading - half : 1u;
        // CS high: the chip's minimum, and the SCK idle time before the next CS fall.
        const uint32_t idle = cycles_at_least(with_margin(n.min_idle_before_cs_ns), hz);
        uint32_t high = cycles_at_least(with_margin(n.min_cs_high_ns), hz);
        if (idle > tail && idle - tail > high) high = idle - tail;
        if (high < 2u) high = 2u;
        // Throughput: stretch the CS high time until a frame takes long enough.
        const uint32_t frame = lead + 15u * period + half + tail + high;
        const uint32_t min_frame = cycles_at_least(with_margin(n.min_frame_period_ns), hz);
        if (n.min_frame_period_ns > 0 && frame < min_frame) high += min_frame - frame;
        if (period - 2u > 255u || lead - 1u > 255u || tail - 1u > 255u || high - 2u > 255u) continue;
        out.ok = true;
        out.prescale = prescale;
        out.sckdiv = static_cast<uint8_t>(period - 2u);
        out.pcssck = static_cast<uint8_t>(lead - 1u);
        out.sckpcs = static_cast<uint8_t>(tail - 1u);
        out.dbt = static_cast<uint8_t>(high - 2u);
        out.frame = lpspi_frame_timing(functional_clock_hz, n.mode, prescale, out.sckdiv, out.pcssck, out.sckpcs,
                                       out.dbt);
        return out;
    }
    return out;
}

}  // namespace board
}  // namespace avc
