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
    return shutdown();  // start with the amplifier input floating until control writes a code
}

bool Mcp4922::send_and_latch(const uint16_t* words) {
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

bool Mcp4922::write(uint16_t code_a, uint16_t code_b) {
    const uint16_t words[2] = {command(0, code_a, buffered_, true), command(1, code_b, buffered_, true)};
    return send_and_latch(words);
}

bool Mcp4922::shutdown() {
    const uint16_t words[2] = {command(0, 0, buffered_, false), command(1, 0, buffered_, false)};
    return send_and_latch(words);
}

}  // namespace avc
