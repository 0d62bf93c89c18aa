#include "avc/drivers/mcp4922.hpp"

namespace avc {

void Mcp4922::init(hal::SpiBus& bus, uint8_t chip_select, hal::DigitalOut& ldac, bool buffered) {
    bus_ = &bus;
    ldac_ = &ldac;
    chip_select_ = chip_select;
    buffered_ = buffered;
    words_ = 0;
    ldac_->write(true);
    shutdown();  // start with the amplifier input floating until control writes a code
}

void Mcp4922::latch() {
    ldac_->write(false);
    ldac_->write(true);
}

void Mcp4922::write(uint16_t code_a, uint16_t code_b) {
    const uint16_t words[2] = {command(0, code_a, buffered_, true), command(1, code_b, buffered_, true)};
    bus_->transfer16(chip_select_, words, nullptr, 2);
    words_ += 2;
    latch();
}

void Mcp4922::shutdown() {
    const uint16_t words[2] = {command(0, 0, buffered_, false), command(1, 0, buffered_, false)};
    bus_->transfer16(chip_select_, words, nullptr, 2);
    words_ += 2;
    latch();
}

}  // namespace avc
