// MCP4922 driver: 2-channel 12-bit write-only DAC (SYSTEM.md). Command word: b15 A/B
// (1 = B), b14 BUF, b13 GA (1 = 1x), b12 SHDN (1 = active), b11..0 data. Both channels
// are written, then LDAC is pulsed low to latch them at the same instant.
#pragma once

#include <stdint.h>

#include "avc/hal/hal.hpp"

namespace avc {

class Mcp4922 {
public:
    static constexpr uint16_t kChannelB = 1u << 15;
    static constexpr uint16_t kBuffered = 1u << 14;
    static constexpr uint16_t kGain1x = 1u << 13;
    static constexpr uint16_t kActive = 1u << 12;

    static uint16_t command(int channel, uint16_t code, bool buffered, bool active) {
        return static_cast<uint16_t>((channel ? kChannelB : 0u) | (buffered ? kBuffered : 0u) | kGain1x |
                                     (active ? kActive : 0u) | (code & 0x0FFFu));
    }

    void init(hal::SpiBus& bus, uint8_t chip_select, hal::DigitalOut& ldac, bool buffered);
    // Both channels, then one LDAC pulse.
    void write(uint16_t code_a, uint16_t code_b);
    // Shutdown words for both channels (outputs go high-impedance), latched.
    void shutdown();
    uint32_t words() const { return words_; }

private:
    void latch();
    hal::SpiBus* bus_ = nullptr;
    hal::DigitalOut* ldac_ = nullptr;
    uint8_t chip_select_ = 0;
    bool buffered_ = false;
    uint32_t words_ = 0;
};

}  // namespace avc
