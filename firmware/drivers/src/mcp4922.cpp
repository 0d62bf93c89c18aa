#include "avc/drivers/mcp4922.hpp"

namespace avc {

bool Mcp4922::init(hal::SpiBus& bus, uint8_t chip_select, hal::DigitalOut& ldac, hal::Clock& clock, bool buffered) {
    bus_ = &bus;
    ldac_ = &ldac;
    clock_ = &clock;
    chip_select_ = chip_select;
    buffered_ = buffered;
    words_ = 0;
    bus_timeouts_ = 0;
    ldac_->write(true);
    queued_ = false;
    // Until the board sets its bus time: 2 us (two frames at 16 MHz SCK or faster) and tLS.
    set_queue_to_latch_ps(2000000u + kLdacSetupNs * 1000u);
    pulse_cycles_ = static_cast<uint32_t>(
        (static_cast<uint64_t>(kLdacPulseNs) * clock.cycles_per_second() + 999999999ull) / 1000000000ull);
    return shutdown();  // start with the amplifier input floating until control writes a code
}

bool Mcp4922::send_and_latch(const uint16_t* words) {
    if (!end_queued()) return false;  // queued words are overwritten by these before any latch
    // transfer16 returns after CS has risen, so the LDAC setup counts from there.
    if (!bus_->transfer16(chip_select_, words, nullptr, 2)) {
        ++bus_timeouts_;
        return false;
    }
    words_ += 2;
    clock_->delay_ns(kLdacSetupNs);
    ldac_->write(false);
    clock_->delay_ns(kLdacPulseNs);
    ldac_->write(true);
    return true;
}

bool Mcp4922::queue(uint16_t code_a, uint16_t code_b) {
    if (!end_queued()) return false;  // words never latched: these replace them
    const uint16_t words[2] = {command(0, code_a, buffered_, true), command(1, code_b, buffered_, true)};
    queued_at_ = clock_->cycles();
    queued_ = bus_->start16(chip_select_, words, 2, false);
    if (!queued_) ++bus_timeouts_;
    return queued_;
}

bool Mcp4922::end_queued() {
    if (!queued_) return true;
    queued_ = false;
    if (!bus_->finish16(nullptr)) {
        ++bus_timeouts_;
        return false;
    }
    words_ += 2;
    return true;
}

bool Mcp4922::latch_begin() {
    if (!queued_ || !end_queued()) return false;
    // tLS from the last CS rise: the words' bus time plus tLS since the queueing (normally
    // a sample period ago: no wait).
    wait_since(queued_at_, queue_to_latch_cycles_);
    ldac_->write(false);
    ldac_low_at_ = clock_->cycles();
    return true;
}

void Mcp4922::latch_end() {
    wait_since(ldac_low_at_, pulse_cycles_);
    ldac_->write(true);
}

void Mcp4922::wait_since(uint32_t since, uint32_t cycles) {
    // Only the part not yet passed, through the clock's own delay (natively it moves
    // virtual time; on the board it spins on the cycle counter).
    const uint32_t elapsed = clock_->cycles() - since;
    if (elapsed >= cycles) return;
    const uint64_t rest = cycles - elapsed;
    clock_->delay_ns(static_cast<uint32_t>((rest * 1000000000ull + clock_->cycles_per_second() - 1u) /
                                           clock_->cycles_per_second()));
}

bool Mcp4922::write(uint16_t code_a, uint16_t code_b) {
    const uint16_t words[2] = {command(0, code_a, buffered_, true), command(1, code_b, buffered_, true)};
    return send_and_latch(words);
}

bool Mcp4922::shutdown() {
    const uint16_t words[2] = {command(0, 0, buffered_, false), command(1, 0, buffered_, false)};
    return send_and_latch(words);
}

}  // namespace avc
