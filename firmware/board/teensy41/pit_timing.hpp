// Sample-timer arithmetic of the board, portable so the native tests check it: the PIT
// count programmed for a rate, and the sample tick recovered from the DWT cycle counter
// at each interrupt (the PIT does not queue missed periods; elapsed cycles do not lie).
// The period in CPU cycles is the PIT count actually programmed times F_CPU / 24 MHz,
// carried as a whole part and a remainder, so the expected times never drift from the
// interrupts' real ones, whatever the CPU clock.
#pragma once

#include <stdint.h>

namespace avc {
namespace board {

// IntervalTimer refuses LDVAL below 17: at least 18 periods of the timer clock.
constexpr uint32_t kPitMinCounts = 18u;

struct PitSchedule {
    bool ok;                // the rate is exactly pit_hz / counts (otherwise fs_hz would lie)
    uint32_t counts;        // PIT periods of the timer clock; LDVAL = counts - 1
    uint32_t cycles;        // CPU cycles per period, whole part
    uint32_t cycles_rem;    // ... and the remainder, in 1/pit_hz of a cycle
    uint32_t pit_hz;
};

inline PitSchedule pit_schedule(uint32_t pit_hz, uint32_t cpu_hz, uint32_t rate_hz) {
    PitSchedule s{};
    s.pit_hz = pit_hz;
    if (rate_hz == 0 || pit_hz % rate_hz != 0) return s;
    s.counts = pit_hz / rate_hz;
    if (s.counts < kPitMinCounts) return s;
    const uint64_t num = static_cast<uint64_t>(s.counts) * cpu_hz;
    s.cycles = static_cast<uint32_t>(num / pit_hz);
    s.cycles_rem = static_cast<uint32_t>(num % pit_hz);
    s.ok = true;
    return s;
}

// Tick count from cycle timestamps: call start() when the timer starts and on_interrupt()
// first thing in each interrupt; a late or missed interrupt shows as a jump in the ticks.
class TickCounter {
public:
    void start(const PitSchedule& s, uint32_t now_cycles) {
        s_ = s;
        tick_ = 0;
        frac_ = 0;
        next_due_ = now_cycles;
        advance(1);
    }

    uint32_t on_interrupt(uint32_t now_cycles) {
        const int32_t late = static_cast<int32_t>(now_cycles - next_due_);
        // Whole periods past the due time are periods that had no interrupt.
        uint32_t periods = 1;
        if (late > 0) periods += static_cast<uint32_t>(late) / s_.cycles;
        tick_ += periods;
        advance(periods);
        return tick_;
    }

private:
    // In closed form: after a debugger halt thousands of periods pass in one interrupt.
    void advance(uint32_t periods) {
        next_due_ += periods * s_.cycles;
        const uint64_t frac = frac_ + static_cast<uint64_t>(periods) * s_.cycles_rem;
        next_due_ += static_cast<uint32_t>(frac / s_.pit_hz);
        frac_ = static_cast<uint32_t>(frac % s_.pit_hz);
    }

    PitSchedule s_{};
    uint32_t tick_ = 0;
    uint32_t frac_ = 0;
    uint32_t next_due_ = 0;
};

}  // namespace board
}  // namespace avc
