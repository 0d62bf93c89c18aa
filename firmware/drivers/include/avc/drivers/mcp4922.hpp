// MCP4922 driver: 2-channel 12-bit write-only DAC (MCP4902/4912/4922 data sheet).
// Command word: b15 A/B (1 = B), b14 BUF, b13 GA (1 = 1x), b12 SHDN (1 = active),
// b11..0 data. Both channels are written, then LDAC is pulsed low to latch them at the
// same instant, with the data sheet's LDAC timing measured from the bus's CS rise.
#pragma once

#include <stdint.h>

#include "avc/hal/hal.hpp"
#include "avc/hal/spi_timing.hpp"

namespace avc {

class Mcp4922 {
public:
    static constexpr uint16_t kChannelB = 1u << 15;
    static constexpr uint16_t kBuffered = 1u << 14;
    static constexpr uint16_t kGain1x = 1u << 13;
    static constexpr uint16_t kActive = 1u << 12;

    // LDAC timing (data sheet, SPI timing table, VDD 2.7-5.5 V), waited with margin:
    //  tLS >= 40 ns: CS rise to LDAC fall (45 ns); tLD >= 100 ns: LDAC low pulse (110 ns).
    static constexpr uint32_t kLdacSetupNs = 45;
    static constexpr uint32_t kLdacPulseNs = 110;

    // What the chip needs from the bus (same table): SCK <= 20 MHz, tHI, tLO >= 15 ns;
    // SPI mode 0,0 (SCK idles low, SDI latched on rising edges), so tCSSR (40 ns, only
    // when CS falls with SCK high) does not apply; tSU >= 15 ns: the first bit is set at CS
    // fall; tCHS >= 15 ns: last SCK rise to CS rise; tCSH >= 15 ns: CS high;
    // tIDLE >= 40 ns: SCK idle before CS falls. Write-only: no MISO timing.
    static constexpr hal::SpiTimingNeeds kBusNeeds{
        0,    // mode 0,0
        50,   // 1 / 20 MHz
        15,   // tHI, tLO
        0,    // write-only
        0,    // write-only
        15,   // tSU for the first bit
        15,   // tCHS (mode 0: the rising edges are the leading ones)
        15,   // tCSH
        40,   // tIDLE
        0,    // no conversion throughput limit
    };

    static uint16_t command(int channel, uint16_t code, bool buffered, bool active) {
        return static_cast<uint16_t>((channel ? kChannelB : 0u) | (buffered ? kBuffered : 0u) | kGain1x |
                                     (active ? kActive : 0u) | (code & 0x0FFFu));
    }

    // clock times the LDAC pulse. False: the bus failed.
    bool init(hal::SpiBus& bus, uint8_t chip_select, hal::DigitalOut& ldac, hal::Clock& clock, bool buffered);
    // Both channels, then one LDAC pulse. False: the bus failed and nothing was latched.
    bool write(uint16_t code_a, uint16_t code_b);
    // Shutdown words for both channels (outputs go high-impedance), latched.
    bool shutdown();
    // The same in parts for a pipelined sample loop: queue() puts both words on the bus
    // and returns; latch_begin() (normally a sample later) waits for them if they are still
    // on the wire, keeps tLS from their last CS rise (timed on the clock from the queueing,
    // since the bus does not say when CS rose) and pulls LDAC low; latch_end() keeps LDAC
    // low for tLD and raises it, so the caller's work in between counts towards tLD.
    // False from either of the first two: the bus failed and nothing is latched.
    bool queue(uint16_t code_a, uint16_t code_b);
    bool latch_begin();
    void latch_end();
    bool queued() const { return queued_; }
    // The bus time of the two words and tLS, from the queueing (ps): set by the board from
    // its bus setting.
    void set_queue_to_latch_ps(uint64_t ps) {
        queue_to_latch_cycles_ = static_cast<uint32_t>(ps * (clock_->cycles_per_second() / 1000000u) / 1000000u) + 1u;
    }
    uint32_t words() const { return words_; }
    uint32_t bus_timeouts() const { return bus_timeouts_; }

private:
    bool send_and_latch(const uint16_t* words);
    hal::SpiBus* bus_ = nullptr;
    hal::DigitalOut* ldac_ = nullptr;
    hal::Clock* clock_ = nullptr;
    uint8_t chip_select_ = 0;
    bool buffered_ = false;
    uint32_t words_ = 0;
    uint32_t bus_timeouts_ = 0;
    bool queued_ = false;
    uint32_t queued_at_ = 0;
    uint32_t ldac_low_at_ = 0;
    uint32_t queue_to_latch_cycles_ = 0;
    uint32_t pulse_cycles_ = 0;
    void wait_since(uint32_t since, uint32_t cycles);
    // Words still queued end on the bus (counted); false: the bus failed.
    bool end_queued();
};

}  // namespace avc
