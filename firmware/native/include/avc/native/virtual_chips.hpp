// Word-level models of the AD7928 and MCP4922 that the firmware's real drivers talk to
// natively (tests, the simulator, the virtual board). They follow the data sheets:
// power-up dummies, control register, one-frame pipeline, channel ID in every result,
// LDAC latching, shutdown. Every frame arrives with its edge times in virtual time
// (picoseconds), and each model checks its own data sheet's timing parameters; every
// violation, like every malformed word, counts as a protocol error (and per parameter).
//
// The models' limits are written here from the data sheets, independently of the
// drivers' stated needs (firmware/drivers): a driver or board setting that asks for too
// little is caught here, not assumed right.
#pragma once

#include <stdint.h>

#include "avc/hal/hal.hpp"
#include "avc/hal/spi_timing.hpp"

namespace avc {
namespace native {

// Time of a native board: buses, pins and the cycle counter share it. The harness moves
// it to each sample's start; bus frames and delays advance it.
class VirtualTime {
public:
    uint64_t now_ps() const { return now_ps_; }
    void advance_ps(uint64_t ps) { now_ps_ += ps; }
    void advance_to_ps(uint64_t t) {
        if (t > now_ps_) now_ps_ = t;
    }

private:
    uint64_t now_ps_ = 0;
};

// One frame on the wires: when chip select fell and rose, when the first SCK edge came,
// and the bus setting (edge spacing, mode, the master's input setup time).
struct SpiFrame {
    uint64_t cs_fall_ps;
    uint64_t first_edge_ps;
    uint64_t cs_rise_ps;
    const hal::SpiFrameTiming* timing;
    uint32_t master_setup_ps;  // the MCU's input setup before its sampling edge
};

// One SPI device: one 16-bit frame per chip-select assertion.
class SpiPeer {
public:
    virtual uint16_t frame(uint16_t mosi, const SpiFrame& f) = 0;

protected:
    ~SpiPeer() = default;
};

// Counts of violated timing parameters, by parameter (a model's own enum as index).
template <int N>
struct TimingViolations {
    uint32_t count[N] = {};
    uint32_t total() const {
        uint32_t t = 0;
        for (uint32_t c : count) t += c;
        return t;
    }
};

class Ad7928Model final : public SpiPeer {
public:
    enum class Fault : uint8_t { kNone, kWrongChannelId, kSilent, kStuckHigh };
    // AD7908/AD7918/AD7928 data sheet, timing specifications at AVDD = 2.7-3.6 V (the
    // board runs the chip at 3.3 V; the 3 V column is the binding one).
    enum Param : uint8_t {
        kMode,        // SCLK idles high, DOUT changes on falling edges: SPI mode 2
        kFsclk,       // fSCLK 10 kHz .. 20 MHz
        kMarkSpace,   // t5, t6: SCLK low and high >= 0.4 tSCLK
        kT2,          // CS falling to SCLK (first edge): >= 10 ns
        kT3,          // CS falling until DOUT leaves three-state: <= 35 ns, then the master's setup
        kT4,          // data access after an SCLK falling edge: <= 40 ns, then the master's setup
        kT9,          // DIN setup before an SCLK falling edge: >= 10 ns
        kT10,         // DIN hold after an SCLK falling edge: >= 5 ns
        kT11,         // 16th SCLK falling edge to CS high: >= 20 ns
        kQuiet,       // tQUIET: CS high (end of a read) to the next CS fall: >= 50 ns
        kThroughput,  // at most 1 MSPS: CS fall to CS fall >= 1 us
        kParams
    };
    static constexpr uint64_t kSclkMinPeriodPs = 50000;      // 20 MHz
    static constexpr uint64_t kSclkMaxPeriodPs = 100000000;  // 10 kHz
    static constexpr uint64_t kT2Ps = 10000;
    static constexpr uint64_t kT3Ps = 35000;
    static constexpr uint64_t kT4Ps = 40000;
    static constexpr uint64_t kT9Ps = 10000;
    static constexpr uint64_t kT10Ps = 5000;
    static constexpr uint64_t kT11Ps = 20000;
    static constexpr uint64_t kQuietPs = 50000;
    static constexpr uint64_t kConversionPeriodPs = 1000000;

    explicit Ad7928Model(float refin_v = 2.5f) : refin_v_(refin_v) {}

    void set_input(int channel, float volts) { input_v_[channel & 7] = volts; }
    void set_fault(Fault f) { fault_ = f; }

    uint16_t frame(uint16_t din, const SpiFrame& f) override {
        ++frames_;
        check_timing(f);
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
    const TimingViolations<kParams>& timing() const { return timing_; }
    bool ready() const { return powered_ && configured_; }

private:
    void violate(Param p) {
        ++timing_.count[p];
        ++protocol_errors_;
    }

    void check_timing(const SpiFrame& f) {
        const hal::SpiFrameTiming& t = *f.timing;
        const uint64_t period = t.sck_period_ps;
        // Mode 2: the leading edge falls, so the first half period is SCLK low.
        const uint64_t low = t.sck_first_half_ps;
        const uint64_t high = period - low;
        const uint64_t lead = f.first_edge_ps - f.cs_fall_ps;
        if (t.mode != 2) violate(kMode);
        if (period < kSclkMinPeriodPs || period > kSclkMaxPeriodPs) violate(kFsclk);
        if (10 * low < 4 * period || 10 * high < 4 * period) violate(kMarkSpace);
        if (lead < kT2Ps) violate(kT2);
        // The master takes the leading zero at the first falling edge and every later bit
        // one period after the falling edge that clocked it out. Its input setup time is
        // the one figure these checks share with the board's settings (the i.MX's, which
        // the board assumes: board_config.h kLpspiInputSetupNs); t3 and t4 are only as
        // independent of the board as that assumption.
        if (lead < kT3Ps + f.master_setup_ps) violate(kT3);
        if (period < kT4Ps + f.master_setup_ps) violate(kT4);
        // DIN: the master changes it at rising edges (and at CS fall for the first bit).
        if (high < kT9Ps || lead < kT9Ps) violate(kT9);
        if (low < kT10Ps) violate(kT10);
        const uint64_t sixteenth_falling = f.first_edge_ps + 15u * period;
        if (f.cs_rise_ps < sixteenth_falling + kT11Ps) violate(kT11);
        if (have_previous_) {
            if (f.cs_fall_ps < previous_cs_rise_ + kQuietPs) violate(kQuiet);
            if (f.cs_fall_ps < previous_cs_fall_ + kConversionPeriodPs) violate(kThroughput);
        }
        have_previous_ = true;
        previous_cs_fall_ = f.cs_fall_ps;
        previous_cs_rise_ = f.cs_rise_ps;
    }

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
    TimingViolations<kParams> timing_{};
    bool have_previous_ = false;
    uint64_t previous_cs_fall_ = 0;
    uint64_t previous_cs_rise_ = 0;
};

class Mcp4922Model final : public SpiPeer {
public:
    // MCP4902/4912/4922 data sheet, SPI timing (VDD 2.7-5.5 V). The part latches SDI on
    // rising SCK edges and takes SPI modes 0,0 and 1,1.
    enum Param : uint8_t {
        kMode,   // mode 0 or 3
        kFsck,   // SCK <= 20 MHz
        kTHi,    // SCK high >= 15 ns
        kTLo,    // SCK low >= 15 ns
        kTCssr,  // CS fall to the first SCK rise >= 40 ns (only when CS falls with SCK high)
        kTSu,    // data setup before a rising edge >= 15 ns
        kTHd,    // data hold after a rising edge >= 10 ns
        kTChs,   // last SCK rise to CS rise >= 15 ns
        kTCsh,   // CS high >= 15 ns
        kTIdle,  // SCK idle before CS falls >= 40 ns
        kTLs,    // CS rise to LDAC fall >= 40 ns
        kTLd,    // LDAC low >= 100 ns
        kParams
    };
    static constexpr uint64_t kSckMinPeriodPs = 50000;
    static constexpr uint64_t kTHiPs = 15000;
    static constexpr uint64_t kTLoPs = 15000;
    static constexpr uint64_t kTCssrPs = 40000;
    static constexpr uint64_t kTSuPs = 15000;
    static constexpr uint64_t kTHdPs = 10000;
    static constexpr uint64_t kTChsPs = 15000;
    static constexpr uint64_t kTCshPs = 15000;
    static constexpr uint64_t kTIdlePs = 40000;
    static constexpr uint64_t kTLsPs = 40000;
    static constexpr uint64_t kTLdPs = 100000;

    explicit Mcp4922Model(float vref_v = 3.3f) : vref_v_(vref_v) {}

    uint16_t frame(uint16_t din, const SpiFrame& f) override {
        ++words_;
        check_timing(f);
        const int ch = (din >> 15) & 1;
        input_[ch] = din & 0x0FFFu;
        input_gain2_[ch] = (din & 0x2000u) == 0;
        input_active_[ch] = (din & 0x1000u) != 0;
        if (!(din & 0x1000u)) ++shutdown_words_;
        if (!ldac_high_) latch(ch);  // LDAC held low: the output follows each write
        return 0;                    // write-only part: MISO is not driven
    }

    // The LDAC pin: a falling edge latches both input registers at once.
    void ldac(bool high, uint64_t now_ps) {
        if (ldac_high_ && !high) {
            if (have_previous_ && now_ps < previous_cs_rise_ + kTLsPs) violate(kTLs);
            ldac_fall_ps_ = now_ps;
            latch(0);
            latch(1);
            ++latches_;
        }
        if (!ldac_high_ && high && now_ps < ldac_fall_ps_ + kTLdPs) violate(kTLd);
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
    uint32_t protocol_errors() const { return protocol_errors_; }
    const TimingViolations<kParams>& timing() const { return timing_; }

private:
    void violate(Param p) {
        ++timing_.count[p];
        ++protocol_errors_;
    }

    void check_timing(const SpiFrame& f) {
        const hal::SpiFrameTiming& t = *f.timing;
        const uint64_t period = t.sck_period_ps;
        const bool idle_high = (t.mode & 2u) != 0;
        const uint64_t first_half = t.sck_first_half_ps;
        const uint64_t high = idle_high ? period - first_half : first_half;
        const uint64_t low = period - high;
        // Rising edges: the leading ones in mode 0, the trailing ones in mode 3.
        const uint64_t first_rise = f.first_edge_ps + (idle_high ? first_half : 0u);
        const uint64_t last_rise = first_rise + 15u * period;
        if (t.mode != 0 && t.mode != 3) violate(kMode);
        if (period < kSckMinPeriodPs) violate(kFsck);
        if (high < kTHiPs) violate(kTHi);
        if (low < kTLoPs) violate(kTLo);
        if (idle_high && first_rise < f.cs_fall_ps + kTCssrPs) violate(kTCssr);
        // The master changes SDI at falling edges (the first bit at CS fall).
        if (low < kTSuPs || first_rise < f.cs_fall_ps + kTSuPs) violate(kTSu);
        if (high < kTHdPs) violate(kTHd);
        if (f.cs_rise_ps < last_rise + kTChsPs) violate(kTChs);
        if (have_previous_) {
            if (f.cs_fall_ps < previous_cs_rise_ + kTCshPs) violate(kTCsh);
            if (f.cs_fall_ps < previous_last_edge_ + kTIdlePs) violate(kTIdle);
        }
        have_previous_ = true;
        previous_cs_rise_ = f.cs_rise_ps;
        previous_last_edge_ = f.cs_rise_ps - t.last_edge_to_cs_ps;
    }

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
    uint32_t protocol_errors_ = 0;
    TimingViolations<kParams> timing_{};
    bool have_previous_ = false;
    uint64_t previous_cs_rise_ = 0;
    uint64_t previous_last_edge_ = 0;
    uint64_t ldac_fall_ps_ = 0;
};

// A bus whose chip selects are served by peers; an unserved chip select reads 0xFFFF
// (MISO pulled up, nobody driving), like an empty socket. Frames follow each other as
// the LPSPI sends them: each one starts at the later of now and the previous chip
// select's rise plus the minimum CS high time, and lasts as its setting says.
class VirtualSpiBus final : public hal::SpiBus {
public:
    static constexpr int kMaxChipSelects = 4;

    VirtualSpiBus(VirtualTime& time, const hal::SpiFrameTiming& timing, uint32_t master_setup_ps)
        : time_(&time), timing_(timing), master_setup_ps_(master_setup_ps) {}

    void attach(uint8_t chip_select, SpiPeer* peer) { peers_[chip_select % kMaxChipSelects] = peer; }
    void set_timing(const hal::SpiFrameTiming& timing) { timing_ = timing; }
    const hal::SpiFrameTiming& timing() const { return timing_; }
    // A stalled bus: frames never complete; transfer16 gives up after the time the board's
    // bus waits (hal::transfer_budget_ps).
    void set_stalled(bool stalled) { stalled_ = stalled; }

    bool transfer16(uint8_t chip_select, const uint16_t* out, uint16_t* in, uint32_t frames) override {
        if (queued_frames_ != 0 && !finish16(nullptr)) return false;
        if (stalled_) {
            time_->advance_ps(hal::transfer_budget_ps(timing_, frames));
            ++timeouts_;
            return false;
        }
        send(chip_select, out, in, frames);
        time_->advance_to_ps(last_cs_rise_ps_);  // the CPU polls until the last CS rise
        frames_ += frames;
        return true;
    }

    // The FIFO form: the frames go on the wire from now on, as the LPSPI sends a queued
    // burst, while the CPU (virtual time) goes on; finish16 waits only for what is left.
    bool start16(uint8_t chip_select, const uint16_t* out, uint32_t frames, bool read) override {
        if (queued_frames_ != 0 || frames == 0 || frames > kMaxQueuedFrames) return false;
        queued_frames_ = frames;
        queued_start_ps_ = time_->now_ps();
        if (stalled_) return true;  // nothing moves; finish16 times out
        send(chip_select, out, read ? queued_in_ : nullptr, frames);
        return true;
    }
    bool finish16(uint16_t* in) override {
        const uint32_t frames = queued_frames_;
        if (frames == 0) return false;
        queued_frames_ = 0;
        if (stalled_) {
            time_->advance_to_ps(queued_start_ps_ + hal::transfer_budget_ps(timing_, frames));
            ++timeouts_;
            return false;
        }
        if (time_->now_ps() < last_cs_rise_ps_) waited_ps_ += last_cs_rise_ps_ - time_->now_ps();
        time_->advance_to_ps(last_cs_rise_ps_);
        if (in != nullptr) {
            for (uint32_t i = 0; i < frames; ++i) in[i] = queued_in_[i];
        }
        frames_ += frames;
        return true;
    }
    uint32_t frames() const { return frames_; }
    uint32_t timeouts() const { return timeouts_; }
    // Virtual time finish16 spent waiting for queued frames (the CPU time not overlapped).
    uint64_t waited_ps() const { return waited_ps_; }

private:
    // Each frame starts at the later of now and the previous chip select's rise plus the
    // minimum CS high time, and lasts as the setting says.
    void send(uint8_t chip_select, const uint16_t* out, uint16_t* in, uint32_t frames) {
        const uint64_t length = hal::frame_length_ps(timing_);
        SpiPeer* peer = peers_[chip_select % kMaxChipSelects];
        uint64_t at = time_->now_ps();
        for (uint32_t i = 0; i < frames; ++i) {
            uint64_t start = at;
            if (have_previous_ && start < last_cs_rise_ps_ + timing_.min_cs_high_ps) {
                start = last_cs_rise_ps_ + timing_.min_cs_high_ps;
            }
            const SpiFrame f{start, start + timing_.cs_to_first_edge_ps, start + length, &timing_, master_setup_ps_};
            const uint16_t v = peer != nullptr ? peer->frame(out[i], f) : 0xFFFFu;
            if (in != nullptr) in[i] = v;
            have_previous_ = true;
            last_cs_rise_ps_ = f.cs_rise_ps;
            at = f.cs_rise_ps;
        }
    }

    VirtualTime* time_;
    hal::SpiFrameTiming timing_;
    uint32_t master_setup_ps_;
    SpiPeer* peers_[kMaxChipSelects] = {};
    bool stalled_ = false;
    bool have_previous_ = false;
    uint64_t last_cs_rise_ps_ = 0;
    uint32_t frames_ = 0;
    uint32_t timeouts_ = 0;
    uint32_t queued_frames_ = 0;
    uint64_t queued_start_ps_ = 0;
    uint16_t queued_in_[kMaxQueuedFrames] = {};
    uint64_t waited_ps_ = 0;
};

// The LDAC wire from an MCU pin to the DAC model, stamped with virtual time.
class LdacWire final : public hal::DigitalOut {
public:
    LdacWire(VirtualTime& time, Mcp4922Model& dac) : time_(&time), dac_(&dac) {}
    void write(bool high) override { dac_->ldac(high, time_->now_ps()); }

private:
    VirtualTime* time_;
    Mcp4922Model* dac_;
};

// The cycle counter of a native board: virtual time at hz, plus whatever a test adds per
// read (set_step) to model computation. delay_ns advances virtual time.
class ManualClock final : public hal::Clock {
public:
    explicit ManualClock(VirtualTime& time, uint32_t hz = 600000000u) : time_(&time), hz_(hz) {}
    uint32_t cycles() override {
        extra_ += step_;
        const unsigned __int128 c = static_cast<unsigned __int128>(time_->now_ps()) * hz_ / 1000000000000ull;
        return static_cast<uint32_t>(c) + extra_;
    }
    uint32_t cycles_per_second() const override { return hz_; }
    void delay_ns(uint32_t ns) override { time_->advance_ps(static_cast<uint64_t>(ns) * 1000u); }
    void set_step(uint32_t per_read) { step_ = per_read; }

private:
    VirtualTime* time_;
    uint32_t hz_;
    uint32_t extra_ = 0;
    uint32_t step_ = 0;
};

}  // namespace native
}  // namespace avc
