// Word-level models of the AD7928 and MCP4922 that the firmware's real drivers talk to
// natively (tests, the QEMU image's SPI peer, the simulator). They follow the datasheet
// behaviour SYSTEM.md lists: power-up dummies, control register, one-frame pipeline,
// channel ID in every result, LDAC latching, shutdown; malformed words are counted.
#pragma once

#include <stdint.h>

#include "avc/hal/hal.hpp"

namespace avc {
namespace native {

// One SPI device: one 16-bit frame per chip-select assertion.
class SpiPeer {
public:
    virtual uint16_t frame(uint16_t mosi) = 0;

protected:
    ~SpiPeer() = default;
};

class Ad7928Model final : public SpiPeer {
public:
    enum class Fault : uint8_t { kNone, kWrongChannelId, kSilent, kStuckHigh };

    explicit Ad7928Model(float refin_v = 2.5f) : refin_v_(refin_v) {}

    void set_input(int channel, float volts) { input_v_[channel & 7] = volts; }
    void set_fault(Fault f) { fault_ = f; }

    uint16_t frame(uint16_t din) override {
        ++frames_;
        // The conversion clocked out now is the channel addressed by the previous frame.
        uint16_t dout = 0;
        if (powered_) dout = static_cast<uint16_t>((current_ << 12) | convert(current_));
        if (fault_ == Fault::kWrongChannelId && powered_) {
            dout = static_cast<uint16_t>((((current_ + 1u) & 7u) << 12) | (dout & 0x0FFFu));
        }
        if (fault_ == Fault::kSilent) dout = 0;
        if (fault_ == Fault::kStuckHigh) dout = 0xFFFF;
        apply(din);
        return dout;
    }

    uint32_t frames() const { return frames_; }
    uint32_t protocol_errors() const { return protocol_errors_; }
    bool ready() const { return powered_ && configured_; }

private:
    uint16_t convert(uint16_t channel) const {
        // Straight binary, 1 LSB = range / 4096, clipped (RANGE = 0 doubles the range).
        const float range = range_refin_ ? refin_v_ : 2.0f * refin_v_;
        float x = input_v_[channel] / range * 4096.0f;
        if (!(x > 0.0f)) x = 0.0f;
        if (x > 4095.0f) x = 4095.0f;
        uint16_t code = static_cast<uint16_t>(x);
        if (!straight_binary_) code ^= 0x800u;  // twos complement around mid-scale
        return code;
    }

    void apply(uint16_t din) {
        if (!powered_) {
            // Two dummy conversions with DIN held high bring the part up.
            if (din == 0xFFFFu) {
                if (++dummies_ >= 2) powered_ = true;
            } else {
                ++protocol_errors_;
                dummies_ = 0;
            }
            return;
        }
        if (din & 0x8000u) {
            const uint16_t pm = (din >> 8) & 3u;
            if (pm != 3u) ++protocol_errors_;  // only normal operation is modelled
            sequencer_ = (din & 0x4000u) != 0;
            const bool shadow = (din & 0x0080u) != 0;
            if (sequencer_ && shadow) ++protocol_errors_;  // shadow-register sequences: not modelled
            range_refin_ = (din & 0x0020u) != 0;
            straight_binary_ = (din & 0x0010u) != 0;
            const uint16_t address = (din >> 10) & 7u;
            configured_ = true;
            if (sequencer_) {
                sequence_last_ = address;
                current_ = 0;  // the sequence runs 0 .. ADD
            } else {
                current_ = address;
            }
            return;
        }
        if (!configured_) {
            ++protocol_errors_;
            return;
        }
        // WRITE = 0: the register keeps its contents; a sequence steps on.
        if (sequencer_) current_ = current_ >= sequence_last_ ? 0 : static_cast<uint16_t>(current_ + 1);
    }

    float refin_v_;
    float input_v_[8] = {};
    Fault fault_ = Fault::kNone;
    bool powered_ = false;
    bool configured_ = false;
    bool sequencer_ = false;
    bool range_refin_ = true;
    bool straight_binary_ = true;
    uint8_t dummies_ = 0;
    uint16_t current_ = 0;
    uint16_t sequence_last_ = 0;
    uint32_t frames_ = 0;
    uint32_t protocol_errors_ = 0;
};

class Mcp4922Model final : public SpiPeer {
public:
    explicit Mcp4922Model(float vref_v = 3.3f) : vref_v_(vref_v) {}

    uint16_t frame(uint16_t din) override {
        ++words_;
        const int ch = (din >> 15) & 1;
        input_[ch] = din & 0x0FFFu;
        input_gain2_[ch] = (din & 0x2000u) == 0;
        input_active_[ch] = (din & 0x1000u) != 0;
        if (!(din & 0x1000u)) ++shutdown_words_;
        if (!ldac_high_) latch(ch);  // LDAC held low: the output follows each write
        return 0;                    // write-only part: MISO is not driven
    }

    // The LDAC pin: a falling edge latches both input registers at once.
    void ldac(bool high) {
        if (ldac_high_ && !high) {
            latch(0);
            latch(1);
            ++latches_;
        }
        ldac_high_ = high;
    }

    uint16_t code(int ch) const { return output_[ch]; }
    bool active(int ch) const { return active_[ch]; }
    float output_v(int ch) const {
        if (!active_[ch]) return 0.0f;  // shutdown: high impedance, the amplifier sees 0 V
        return static_cast<float>(output_[ch]) / 4096.0f * vref_v_ * (gain2_[ch] ? 2.0f : 1.0f);
    }
    uint32_t words() const { return words_; }
    uint32_t latches() const { return latches_; }
    uint32_t shutdown_words() const { return shutdown_words_; }

private:
    void latch(int ch) {
        output_[ch] = input_[ch];
        gain2_[ch] = input_gain2_[ch];
        active_[ch] = input_active_[ch];
    }
    float vref_v_;
    uint16_t input_[2] = {};
    bool input_gain2_[2] = {};
    bool input_active_[2] = {};
    uint16_t output_[2] = {};
    bool gain2_[2] = {};
    bool active_[2] = {};
    bool ldac_high_ = true;
    uint32_t words_ = 0;
    uint32_t latches_ = 0;
    uint32_t shutdown_words_ = 0;
};

// A bus whose chip selects are served by peers; an unserved chip select reads 0xFFFF
// (MISO pulled up, nobody driving), like an empty socket.
class VirtualSpiBus final : public hal::SpiBus {
public:
    static constexpr int kMaxChipSelects = 4;
    void attach(uint8_t chip_select, SpiPeer* peer) { peers_[chip_select % kMaxChipSelects] = peer; }
    void transfer16(uint8_t chip_select, const uint16_t* out, uint16_t* in, uint32_t frames) override {
        SpiPeer* peer = peers_[chip_select % kMaxChipSelects];
        for (uint32_t i = 0; i < frames; ++i) {
            const uint16_t v = peer != nullptr ? peer->frame(out[i]) : 0xFFFFu;
            if (in != nullptr) in[i] = v;
        }
        frames_ += frames;
    }
    uint32_t frames() const { return frames_; }

private:
    SpiPeer* peers_[kMaxChipSelects] = {};
    uint32_t frames_ = 0;
};

// The LDAC wire from an MCU pin to the DAC model.
class LdacWire final : public hal::DigitalOut {
public:
    explicit LdacWire(Mcp4922Model& dac) : dac_(&dac) {}
    void write(bool high) override { dac_->ldac(high); }

private:
    Mcp4922Model* dac_;
};

// A clock whose cycle count the harness sets (time is passed in, never read).
class ManualClock final : public hal::Clock {
public:
    explicit ManualClock(uint32_t hz = 600000000u) : hz_(hz) {}
    uint32_t cycles() override { return now_ += step_; }
    uint32_t cycles_per_second() const override { return hz_; }
    void set(uint32_t now) { now_ = now; }
    void set_step(uint32_t per_read) { step_ = per_read; }

private:
    uint32_t hz_;
    uint32_t now_ = 0;
    uint32_t step_ = 0;
};

}  // namespace native
}  // namespace avc
