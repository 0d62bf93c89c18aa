// The real drivers and the sample loop against word-level chip models (datasheet
// behaviour), including a chip that answers with wrong channel IDs and one that is silent.
#include <gtest/gtest.h>

#include <memory>
#include <vector>

#include "avc/app/sample_loop.hpp"
#include "avc/native/virtual_board.hpp"
#include "board_timing.hpp"
#include "test_plant.hpp"

#ifndef AVC_LONG_TEST_SAMPLES
#define AVC_LONG_TEST_SAMPLES 10000000
#endif

namespace {

using avc::native::Ad7928Model;
using avc::native::Mcp4922Model;

// Records every word on its way to a peer (the bus and its timing stay the real ones).
class RecordingPeer final : public avc::native::SpiPeer {
public:
    explicit RecordingPeer(avc::native::SpiPeer* peer) : peer_(peer) {}
    uint16_t frame(uint16_t mosi, const avc::native::SpiFrame& f) override {
        sent.push_back(mosi);
        return peer_ != nullptr ? peer_->frame(mosi, f) : 0xFFFFu;
    }
    std::vector<uint16_t> sent;

private:
    avc::native::SpiPeer* peer_;
};

// A bus with the board's timing for a chip, and the time it runs in.
struct TimedBus {
    explicit TimedBus(const avc::board::LpspiTiming& t) : bus(time, t.frame, avc::board::kLpspiInputSetupNs * 1000u) {}
    avc::native::VirtualTime time;
    avc::native::VirtualSpiBus bus;
    avc::native::ManualClock clock{time};
};

uint16_t expected_code(float volts) {
    // AD7928 transfer function for RANGE = 1: 1 LSB = 2.5 V / 4096, straight binary.
    const float x = volts / 2.5f * 4096.0f;
    return static_cast<uint16_t>(x < 0 ? 0 : (x > 4095 ? 4095 : x));
}

TEST(Ad7928, PowerUpSendsTwoDummiesThenTheControlWord) {
    Ad7928Model chip;
    RecordingPeer peer(&chip);
    TimedBus wires(avc::board::adc_bus_timing());
    wires.bus.attach(0, &peer);
    avc::Ad7928 adc;
    ASSERT_TRUE(adc.init(wires.bus, 0, 8, avc::Ad7928Addressing::kExplicit));
    ASSERT_EQ(peer.sent.size(), 3u);
    EXPECT_EQ(peer.sent[0], 0xFFFF);
    EXPECT_EQ(peer.sent[1], 0xFFFF);
    // WRITE | ADD = 0 | PM = 11 | RANGE | CODING, from the datasheet bit positions.
    EXPECT_EQ(peer.sent[2], (1u << 15) | (3u << 8) | (1u << 5) | (1u << 4));
    EXPECT_TRUE(chip.ready());
    EXPECT_EQ(chip.protocol_errors(), 0u);
}

class Pipeline : public ::testing::TestWithParam<std::tuple<int, avc::Ad7928Addressing>> {};

TEST_P(Pipeline, EveryChannelGetsItsOwnConversion) {
    const int channels = std::get<0>(GetParam());
    Ad7928Model chip;
    TimedBus wires(avc::board::adc_bus_timing());
    wires.bus.attach(0, &chip);
    avc::Ad7928 adc;
    adc.init(wires.bus, 0, static_cast<uint8_t>(channels), std::get<1>(GetParam()));
    for (int k = 0; k < 50; ++k) {
        float v[8];
        for (int ch = 0; ch < 8; ++ch) {
            v[ch] = 0.1f + 0.29f * static_cast<float>(ch) + 0.001f * static_cast<float>(k);
            chip.set_input(ch, v[ch]);
        }
        uint16_t codes[8] = {};
        EXPECT_EQ(adc.read(codes), 0u);
        for (int ch = 0; ch < channels; ++ch) EXPECT_EQ(codes[ch], expected_code(v[ch])) << "k " << k << " ch " << ch;
    }
    EXPECT_EQ(adc.id_errors(), 0u);
    EXPECT_EQ(chip.protocol_errors(), 0u);
}

INSTANTIATE_TEST_SUITE_P(Modes, Pipeline,
                         ::testing::Values(std::make_tuple(8, avc::Ad7928Addressing::kExplicit),
                                           std::make_tuple(5, avc::Ad7928Addressing::kExplicit),
                                           std::make_tuple(1, avc::Ad7928Addressing::kExplicit),
                                           std::make_tuple(8, avc::Ad7928Addressing::kSequencer),
                                           std::make_tuple(3, avc::Ad7928Addressing::kSequencer)));

TEST(Ad7928, WrongChannelIdIsCountedAndFlagged) {
    Ad7928Model chip;
    chip.set_fault(Ad7928Model::Fault::kWrongChannelId);
    TimedBus wires(avc::board::adc_bus_timing());
    wires.bus.attach(0, &chip);
    avc::Ad7928 adc;
    adc.init(wires.bus, 0, 8, avc::Ad7928Addressing::kExplicit);
    uint16_t codes[8];
    for (int k = 0; k < 10; ++k) EXPECT_EQ(adc.read(codes), 0xFFu);
    EXPECT_EQ(adc.id_errors(), 80u);
}

TEST(Ad7928, SilentAndStuckHighChipsAreFlagged) {
    for (auto fault : {Ad7928Model::Fault::kSilent, Ad7928Model::Fault::kStuckHigh}) {
        Ad7928Model chip;
        chip.set_fault(fault);
        TimedBus wires(avc::board::adc_bus_timing());
        wires.bus.attach(0, &chip);
        avc::Ad7928 adc;
        adc.init(wires.bus, 0, 8, avc::Ad7928Addressing::kExplicit);
        uint16_t codes[8];
        const uint32_t bad = adc.read(codes);
        // All zeros looks like channel 0 at code 0 (a rail: the controller's stuck-sensor
        // detector takes it from there); every other channel is caught by its ID.
        EXPECT_EQ(bad, fault == Ad7928Model::Fault::kSilent ? 0xFEu : 0xFFu);
    }
    // No chip at all on the bus: MISO pulled high, every frame flagged.
    TimedBus empty(avc::board::adc_bus_timing());
    avc::Ad7928 adc;
    adc.init(empty.bus, 0, 4, avc::Ad7928Addressing::kExplicit);
    uint16_t codes[8];
    EXPECT_EQ(adc.read(codes), 0x0Fu);
}

TEST(Mcp4922, WordsCarryTheDatasheetBitsAndLdacLatchesBoth) {
    Mcp4922Model chip;
    RecordingPeer peer(&chip);
    TimedBus wires(avc::board::dac_bus_timing());
    wires.bus.attach(1, &peer);
    avc::native::LdacWire ldac(wires.time, chip);
    avc::Mcp4922 dac;
    dac.init(wires.bus, 1, ldac, wires.clock, false);
    peer.sent.clear();
    dac.write(1000, 3000);
    ASSERT_EQ(peer.sent.size(), 2u);
    EXPECT_EQ(peer.sent[0], (1u << 13) | (1u << 12) | 1000u);               // A, unbuffered, 1x, active
    EXPECT_EQ(peer.sent[1], (1u << 15) | (1u << 13) | (1u << 12) | 3000u);  // B
    EXPECT_EQ(chip.code(0), 1000);
    EXPECT_EQ(chip.code(1), 3000);
    EXPECT_NEAR(chip.output_v(1), 3000.0 / 4096.0 * 3.3, 1e-6);
    dac.shutdown();
    EXPECT_FALSE(chip.active(0));
    EXPECT_FALSE(chip.active(1));
    EXPECT_EQ(chip.output_v(0), 0.0f);
    EXPECT_EQ(chip.protocol_errors(), 0u);
}

TEST(Mcp4922, OutputsChangeOnlyAtTheLdacEdge) {
    Mcp4922Model chip;
    TimedBus wires(avc::board::dac_bus_timing());
    wires.bus.attach(1, &chip);
    avc::native::LdacWire ldac(wires.time, chip);
    avc::Mcp4922 dac;
    dac.init(wires.bus, 1, ldac, wires.clock, true);
    dac.write(100, 200);
    // A word on the bus without an LDAC edge leaves the outputs as they were.
    const uint16_t word = avc::Mcp4922::command(0, 4000, true, true);
    wires.bus.transfer16(1, &word, nullptr, 1);
    EXPECT_EQ(chip.code(0), 100);
    wires.clock.delay_ns(40);
    ldac.write(false);
    wires.clock.delay_ns(100);
    ldac.write(true);
    EXPECT_EQ(chip.code(0), 4000);
    EXPECT_EQ(chip.code(1), 200);
    EXPECT_EQ(chip.protocol_errors(), 0u);
}

// The whole per-sample path with virtual chips.
struct Rig : avc::native::VirtualBoard {
    explicit Rig(int n_sensors, bool configure = true) {
        wire();
        if (configure) {
            avc_config_t cfg = avc::default_config();
            cfg.n_sensors = n_sensors;
            cfg.algorithm = AVC_ALGO_SIMO;
            static float f[2] = {500.0f, 5000.0f};
            static float re[2 * AVC_MAX_SENSORS] = {}, im[2 * AVC_MAX_SENSORS] = {};
            for (float& x : re) x = 0.1f;
            const avc_table_t t{2, f, re, im};
            EXPECT_EQ(controller.configure(cfg, &t, nullptr, nullptr), AVC_OK);
            controller.enable();
        }
        start(avc::SampleLoopConfig{});
    }
};

// Exact mid-code voltages so the expected code is unambiguous.
float code_volts(uint16_t code) { return (static_cast<float>(code) + 0.5f) * 2.5f / 4096.0f; }
uint16_t pattern(uint32_t tick, int ch) { return static_cast<uint16_t>(1 + (tick * 7u + static_cast<uint32_t>(ch) * 523u) % 4094u); }

TEST(SampleLoop, NoSampleIsLostOrMisattributed) {
    auto rig = std::make_unique<Rig>(8);
    const uint32_t n = AVC_LONG_TEST_SAMPLES;
    uint32_t next_expected = 0;
    uint32_t mismatches = 0;
    avc::SampleRecord r;
    for (uint32_t tick = 0; tick < n; ++tick) {
        // The chip converts channel j of this sample in frame j: inputs for this tick.
        for (int ch = 0; ch < 8; ++ch) rig->adc_chip.set_input(ch, code_volts(pattern(tick, ch)));
        rig->sample(tick);
        if ((tick & 63u) == 63u || tick + 1 == n) {
            while (rig->queue.pop(r)) {
                if (r.tick != next_expected) ++mismatches;
                for (int ch = 0; ch < 8; ++ch) mismatches += r.adc[ch] != pattern(r.tick, ch);
                ++next_expected;
            }
        }
    }
    EXPECT_EQ(next_expected, n);
    EXPECT_EQ(mismatches, 0u);
    EXPECT_EQ(rig->queue.dropped(), 0u);
    EXPECT_EQ(rig->loop.status().missed_ticks, 0u);
    EXPECT_EQ(rig->loop.status().flagged_samples, 0u);
    EXPECT_EQ(rig->adc.id_errors(), 0u);
    EXPECT_EQ(rig->adc_chip.protocol_errors(), 0u);
    EXPECT_EQ(rig->dac_chip.protocol_errors(), 0u);
    EXPECT_EQ(rig->loop.status().samples, n);
}

TEST(SampleLoop, MissedAndLateInterruptsAreCounted) {
    auto rig = std::make_unique<Rig>(1);
    rig->sample(0);
    rig->sample(1);
    rig->sample(5);  // three periods without an interrupt
    EXPECT_EQ(rig->loop.status().missed_ticks, 3u);
    EXPECT_EQ(rig->loop.status().late_samples, 0u);
    // The path's own time is its bus traffic (virtual time at 600 MHz): 8 ADC frames,
    // 2 DAC frames and the LDAC pulse, well inside a 50 us period.
    const uint32_t bus_cycles = rig->loop.status().last_cycles;
    const double frame_adc = static_cast<double>(avc::hal::frame_period_ps(rig->adc_bus.timing()));
    EXPECT_GT(bus_cycles, 8 * frame_adc * 600e6 / 1e12);
    EXPECT_LT(bus_cycles, 30000u);
    // 600 MHz / 20 kHz = 30000 cycles per period; a path that takes longer is late.
    rig->clock.set_step(40000);
    rig->sample(6);
    EXPECT_EQ(rig->loop.status().late_samples, 1u);
    EXPECT_EQ(rig->loop.status().last_cycles, 40000u + bus_cycles);
}

TEST(SampleLoop, ABadFrameIsFlaggedAndNeverUsed) {
    auto rig = std::make_unique<Rig>(1);
    for (uint32_t k = 0; k < 100; ++k) {
        rig->adc_chip.set_input(0, 1.65f);
        rig->sample(k);
    }
    rig->adc_chip.set_fault(Ad7928Model::Fault::kWrongChannelId);
    rig->adc_chip.set_input(0, 2.4f);  // a large excursion that must not reach the bias tracker
    const float bias_before = rig->loop.bias_v(0);
    rig->sample(100);
    EXPECT_EQ(rig->loop.status().flagged_samples, 1u);
    EXPECT_EQ(rig->loop.bias_v(0), bias_before);
    avc::SampleRecord r{};
    while (rig->queue.pop(r)) {
    }
    EXPECT_EQ(r.bad_channels, 0xFFu);
}

TEST(SampleLoop, BiasIsTrackedAndRemoved) {
    auto rig = std::make_unique<Rig>(1);
    const double fs = 20000.0;
    // Conditioning output sits at 1.60 V, not the nominal 1.65 V, with a 2500 Hz tone.
    for (uint32_t k = 0; k < 200000; ++k) {
        rig->adc_chip.set_input(0, static_cast<float>(1.60 + 0.2 * std::sin(2 * 3.14159265358979 * 2500.0 * k / fs)));
        rig->sample(k);
        avc::SampleRecord r;
        while (rig->queue.pop(r)) {
        }
    }
    // 10 s = 5 time constants of 2 s: within 0.7 % of the 50 mV offset, plus quantisation.
    EXPECT_NEAR(rig->loop.bias_v(0), 1.60, 0.05 * 0.007 + 2.5 / 4096.0);
}

TEST(SampleLoop, ControllerFaultShutsTheDacDown) {
    auto rig = std::make_unique<Rig>(1);
    for (uint32_t k = 0; k < 2000; ++k) {
        rig->adc_chip.set_input(0, 1.65f + 0.05f * static_cast<float>(std::sin(0.785 * k)));
        rig->sample(k);
    }
    EXPECT_TRUE(rig->dac_chip.active(0));
    // Sensor stuck at the low rail (code 0): dropped, no sensor left, fade, then shutdown.
    rig->adc_chip.set_input(0, 0.0f);
    for (uint32_t k = 2000; k < 2000 + 2000; ++k) rig->sample(k);
    avc_status_t st;
    rig->controller.status(&st);
    EXPECT_TRUE(st.faults & AVC_FAULT_SENSOR_FAILED);
    EXPECT_EQ(st.state, AVC_STATE_FAULTED);
    EXPECT_FALSE(rig->dac_chip.active(0));
    EXPECT_EQ(rig->loop.status().dac_shutdowns, 1u);
}

}  // namespace
