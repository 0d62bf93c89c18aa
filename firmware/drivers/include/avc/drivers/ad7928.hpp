// AD7928 driver: 8-channel 12-bit SAR ADC on 16-bit SPI frames (docs/HARDWARE.md).
//
// Control word: WRITE b15, SEQ b14, ADD2..0 b12..10, PM1..0 b9..8 (11 normal), SHADOW b7,
// RANGE b5 (1: 0..REFIN), CODING b4 (1: straight binary). Result frame: b15 = 0, b14..12
// the channel converted, b11..0 data. The address written in frame k selects the channel
// converted in frame k + 1, so one sample of n channels is n frames: frame j returns
// channel j and addresses channel j + 1 (the last one addresses channel 0 for the next
// sample). Every result's channel ID is checked; a mismatch is counted and flagged.
#pragma once

#include <stdint.h>

#include "avc/hal/hal.hpp"
#include "avc/hal/spi_timing.hpp"

namespace avc {

enum class Ad7928Addressing : uint8_t {
    kExplicit,   // WRITE = 1 in every frame, ADD = next channel
    kSequencer,  // SEQ = 1, SHADOW = 0: the chip steps 0..n-1 itself, DIN low (WRITE = 0)
};

class Ad7928 {
public:
    static constexpr int kMaxChannels = 8;
    static constexpr uint16_t kWrite = 1u << 15;
    static constexpr uint16_t kSeq = 1u << 14;
    static constexpr uint16_t kNormalPower = 3u << 8;
    static constexpr uint16_t kShadow = 1u << 7;
    static constexpr uint16_t kRangeRefin = 1u << 5;
    static constexpr uint16_t kStraightBinary = 1u << 4;

    // What the chip needs from the bus (AD7908/AD7918/AD7928 data sheet, timing
    // specifications at AVDD = 3 V, the binding column for a 3.3 V supply):
    //  fSCLK <= 20 MHz; t5, t6 (SCLK low, high) >= 0.4 tSCLK, i.e. 20 ns at 20 MHz;
    //  t3 <= 35 ns: CS falling until DOUT (the leading zero) leaves three-state;
    //  t4 <= 40 ns: data access time after an SCLK falling edge (SPI mode 2: the master
    //     samples one SCLK period after the edge that shifted the bit out);
    //  t2 >= 10 ns: CS to SCLK setup, and t9 >= 10 ns: DIN setup (the first DIN bit is
    //     presented at CS fall);
    //  t11 >= 20 ns: 16th SCLK falling edge to CS high;
    //  tQUIET >= 50 ns: between the end of one read and the next CS fall;
    //  throughput <= 1 MSPS: one conversion per microsecond.
    static constexpr hal::SpiTimingNeeds kBusNeeds{
        2,     // mode: SCLK idles high, DOUT changes and DIN is read on falling edges
        50,    // 1 / 20 MHz
        20,    // 0.4 x 50 ns
        35,    // t3
        40,    // t4
        10,    // t2, t9
        20,    // t11
        50,    // tQUIET
        50,    // tQUIET (the last edge comes before CS rises, so CS high bounds it)
        1000,  // 1 MSPS
    };

    static uint16_t control_word(uint8_t address, bool sequencer) {
        return static_cast<uint16_t>(kWrite | (sequencer ? kSeq : 0u) | ((address & 7u) << 10) |
                                     kNormalPower | kRangeRefin | kStraightBinary);
    }

    // Power-up: two dummy conversions with DIN high, then the control register
    // (normal power, 0..REFIN, straight binary) addressing channel 0 first. False: the
    // bus failed (the part is not brought up).
    bool init(hal::SpiBus& bus, uint8_t chip_select, uint8_t channels, Ad7928Addressing mode);

    // One sample of every channel: codes[channel]; returns the mask of channels whose
    // result frame carried the wrong channel ID or a set leading bit (data not to be used).
    uint32_t read(uint16_t* codes);
    // The same in two halves for a pipelined sample loop: start() queues the frames and
    // returns (the conversions run on the bus meanwhile); collect() takes their results, as
    // read() returns them. False from start(): the bus took nothing (collect then flags
    // every channel with kBusFailed).
    bool start();
    uint32_t collect(uint16_t* codes);
    bool in_flight() const { return in_flight_; }
    // Mask returned by read() when the bus itself failed (a stalled transfer): every
    // channel flagged, plus this bit.
    static constexpr uint32_t kBusFailed = 1u << 31;

    uint32_t id_errors() const { return id_errors_; }
    uint32_t bus_timeouts() const { return bus_timeouts_; }
    uint32_t frames() const { return frames_; }
    uint8_t channels() const { return channels_; }

private:
    hal::SpiBus* bus_ = nullptr;
    uint8_t chip_select_ = 0;
    uint8_t channels_ = 0;
    Ad7928Addressing mode_ = Ad7928Addressing::kExplicit;
    uint16_t out_[kMaxChannels] = {};
    uint16_t in_[kMaxChannels] = {};
    uint32_t id_errors_ = 0;
    uint32_t bus_timeouts_ = 0;
    uint32_t frames_ = 0;
    bool in_flight_ = false;
    uint32_t decode(uint16_t* codes);
    uint32_t fail(uint16_t* codes);
};

}  // namespace avc
