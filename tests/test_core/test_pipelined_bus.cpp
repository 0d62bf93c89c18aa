// The pipelined buses: the LPSPI FIFO form of a transfer, the sample loop that computes
// while its frames are on the wire, 100 kHz with 8 channels inside the chips' data sheets,
// and the two samples of latency it adds, counted at the chips' pins.
#include <gtest/gtest.h>

#include <memory>

#include "avc/app/board_settings.hpp"
#include "avc/native/virtual_board.hpp"
#include "board_timing.hpp"
#include "lpspi_bus.hpp"

namespace {

using avc::native::Ad7928Model;
using avc::native::Mcp4922Model;

constexpr int kPoints = 2;
float g_freqs[kPoints] = {500.0f, 5000.0f};
float g_re[kPoints * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS];
float g_im[kPoints * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS];

std::unique_ptr<avc::native::VirtualBoard> configured_board(float fs_hz, bool pipelined) {
    auto rig = std::make_unique<avc::native::VirtualBoard>();
    rig->wire();
    avc_config_t cfg = avc::default_config();
    cfg.fs_hz = fs_hz;
    cfg.fixed_hz[0] = 2500.0f;
    for (float& x : g_re) x = 0.1f;
    const avc_table_t t{kPoints, g_freqs, g_re, g_im};
    EXPECT_EQ(rig->controller.configure(cfg, &t, nullptr, nullptr), AVC_OK);
    rig->controller.enable();
    avc::SampleLoopConfig lc;
    lc.fs_hz = fs_hz;
    lc.pipelined = pipelined;
    rig->start(lc);
    return rig;
}

TEST(PipelinedBus, TheBoardAcceptsAHundredKilohertzWithEightChannelsOnlyPipelined) {
    avc_board_config_t b = avc::default_board_config();
    b.adc_channels = 8;
    b.fs_hz = 100000.0f;
    avc::DeviceError e;
    EXPECT_FALSE(avc::validate_board_config(b, &e));
    EXPECT_STREQ(e.field, "fs_hz");
    b.bus_pipeline = 1;
    EXPECT_TRUE(avc::validate_board_config(b, &e));
    // The limit: 8 frames of 244 LPSPI cycles at 240 MHz (8 x 1016.7 ns) and 1 us for the
    // interrupt's start: 1 / 9.133 us = 109.5 kHz; the AD7928's 1 MSPS allows 125 kHz.
    EXPECT_NEAR(avc::board::highest_pipelined_rate_hz(8), 1e6 / (8 * 244 / 240.0 + 1.0), 1.0);
    b.fs_hz = 110000.0f;
    EXPECT_FALSE(avc::validate_board_config(b, &e));
    EXPECT_STREQ(e.field, "fs_hz");
    // The limit stated is the fastest rate below 109.49 kHz the 24 MHz sample timer makes
    // exactly: 24 MHz / 240.
    EXPECT_EQ(e.hi, 100000.0f);
    b.bus_pipeline = 2;
    b.fs_hz = 20000.0f;
    EXPECT_FALSE(avc::validate_board_config(b, &e));
    EXPECT_STREQ(e.field, "bus_pipeline");
    EXPECT_TRUE(avc::sample_loop_config(avc::default_board_config()).pipelined == false);
}

TEST(PipelinedBus, AHundredKilohertzRunMeetsEveryDataSheetParameterAndNeverWaits) {
    auto rig = configured_board(100000.0f, true);
    uint64_t adc_waited_at_start = 0, dac_waited_at_start = 0;
    for (uint64_t k = 0; k < 5000; ++k) {
        if (k == 10) {
            adc_waited_at_start = rig->adc_bus.waited_ps();
            dac_waited_at_start = rig->dac_bus.waited_ps();
        }
        for (int ch = 0; ch < 8; ++ch) {
            rig->adc_chip.set_input(ch, 1.65f + 0.3f * sinf(6.2831853f * 2500.0f * static_cast<float>(k) / 1e5f));
        }
        rig->sample(k);
    }
    for (int p = 0; p < Ad7928Model::kParams; ++p) EXPECT_EQ(rig->adc_chip.timing().count[p], 0u) << "AD7928 " << p;
    for (int p = 0; p < Mcp4922Model::kParams; ++p) EXPECT_EQ(rig->dac_chip.timing().count[p], 0u) << "MCP4922 " << p;
    EXPECT_EQ(rig->protocol_errors(), 0u);
    // After the first samples, every frame was off the wire before the interrupt that
    // collects it: no wait at all, where the polled loop waits 10.2 us of every 10 us period
    // (late every sample). The first sample reads at once (nothing was started before it),
    // so its burst for the next one starts 8 us late, and the next few wait it out: each
    // gains the 1.87 us by which a period exceeds a burst.
    EXPECT_GT(adc_waited_at_start, 0u);
    EXPECT_EQ(rig->adc_bus.waited_ps(), adc_waited_at_start);
    EXPECT_EQ(rig->dac_bus.waited_ps(), dac_waited_at_start);
    EXPECT_EQ(rig->loop.status().late_samples, 0u);
    EXPECT_EQ(rig->loop.status().flagged_samples, 0u);
    EXPECT_EQ(rig->loop.status().bus_timeouts, 0u);
    EXPECT_EQ(rig->dac_chip.latches(), 5000u);  // init's shutdown, then one per sample from the second on
    avc_status_t st;
    rig->controller.status(&st);
    EXPECT_EQ(st.state, AVC_STATE_RUNNING);

    auto polled = configured_board(100000.0f, false);
    for (uint64_t k = 0; k < 200; ++k) polled->sample(k);
    EXPECT_EQ(polled->loop.status().late_samples, 200u);
}

// Which record first shows an ADC step, and which sample's DAC words first reach the pins.
struct Latency {
    int adc = -1;
    int dac = -1;
};

Latency measure(bool pipelined) {
    auto rig = configured_board(20000.0f, pipelined);
    Latency seen;
    constexpr uint16_t kHeld = 1234;
    for (uint32_t k = 0; k < 40; ++k) {
        rig->adc_chip.set_input(0, k >= 20 ? 2.0f : 1.0f);
        if (k == 20) rig->loop.request_hold(kHeld, kHeld);  // the DAC words of sample 20 on
        rig->sample(k);
        avc::SampleRecord r{};
        while (rig->queue.pop(r)) {
            if (seen.adc < 0 && r.adc[0] > 2048) seen.adc = static_cast<int>(r.tick) - 20;
        }
        if (seen.dac < 0 && rig->dac_chip.code(0) == kHeld) seen.dac = static_cast<int>(k) - 20;
    }
    return seen;
}

TEST(PipelinedBus, TheLoopGainsExactlyTwoSamplesOfLatency) {
    const Latency polled = measure(false);
    const Latency pipelined = measure(true);
    // Polled: the record of sample k holds its own conversion, and its DAC words are at the
    // pins when the interrupt ends. Pipelined: one sample later each.
    EXPECT_EQ(polled.adc, 0);
    EXPECT_EQ(polled.dac, 0);
    EXPECT_EQ(pipelined.adc, 1);
    EXPECT_EQ(pipelined.dac, 1);
    EXPECT_EQ(pipelined.adc + pipelined.dac - polled.adc - polled.dac, avc::kPipelineDelaySamples);
}

TEST(PipelinedBus, AStalledBusInThePipelineShutsTheOutputDown) {
    auto rig = configured_board(50000.0f, true);
    for (uint32_t k = 0; k < 500; ++k) rig->sample(k);
    ASSERT_TRUE(rig->dac_chip.active(0));
    rig->adc_bus.set_stalled(true);
    rig->sample(500);
    avc_status_t st;
    rig->controller.status(&st);
    EXPECT_EQ(st.state, AVC_STATE_FAULTED);
    EXPECT_TRUE(st.faults & AVC_FAULT_BUS);
    EXPECT_FALSE(rig->dac_chip.active(0));
    rig->adc_bus.set_stalled(false);
    for (uint32_t k = 501; k < 600; ++k) rig->sample(k);
    EXPECT_EQ(rig->loop.status().bus_timeouts, 1u);  // acquisition recovered, the fault stays latched
    EXPECT_FALSE(rig->dac_chip.active(0));

    auto dac_rig = configured_board(50000.0f, true);
    for (uint32_t k = 0; k < 100; ++k) dac_rig->sample(k);
    dac_rig->dac_bus.set_stalled(true);
    dac_rig->sample(100);  // the words queued now never end ...
    dac_rig->sample(101);  // ... so the latch finds them stuck
    dac_rig->controller.status(&st);
    EXPECT_TRUE(st.faults & AVC_FAULT_BUS);
    EXPECT_GE(dac_rig->dac.bus_timeouts(), 1u);
}

// The board's LPSPI in its FIFO form, on a register block in memory.
TEST(PipelinedBus, TheLpspiQueuesTheCommandAndWordsAndMasksReceptionForTheDac) {
    alignas(8) static avc::board::LpspiRegisters regs{};
    avc::native::VirtualTime time;
    avc::native::ManualClock clock(time);
    avc::board::LpspiBus bus;
    bus.init(reinterpret_cast<uintptr_t>(&regs), avc::board::dac_bus_timing(), clock);
    const uint16_t words[2] = {0x3123, 0xB456};
    ASSERT_TRUE(bus.start16(1, words, 2, false));
    EXPECT_TRUE(regs.TCR & avc::board::kTcrRxmsk);
    EXPECT_EQ((regs.TCR >> 24) & 3u, 1u);  // PCS1
    EXPECT_EQ(regs.TCR & 0xFFFu, 15u);     // 16-bit frames
    EXPECT_EQ(regs.TDR, 0xB456u);          // the last word written
    EXPECT_FALSE(bus.start16(1, words, 2, false));  // one transfer in flight
    regs.SR = 0;                           // MBF clear, but two words still wait in the FIFO:
    regs.FSR = 2;                          // not done yet (the module has not taken them)
    clock.set_step(100);
    EXPECT_FALSE(bus.finish16(nullptr));   // ... and it never does: a stall, within the budget
    EXPECT_EQ(bus.timeouts(), 1u);
    clock.set_step(0);
    regs.FSR = 0;
    ASSERT_TRUE(bus.start16(1, words, 2, false));
    EXPECT_TRUE(bus.finish16(nullptr));    // FIFO empty and MBF clear: the frames ended
    EXPECT_EQ(bus.frames(), 2u);
    EXPECT_FALSE(bus.finish16(nullptr));   // nothing in flight any more
    EXPECT_FALSE(bus.start16(0, words, 16, true));  // more than the FIFO holds beside the command

    // Reading: the words come from RDR; a receive FIFO that never fills times out within the
    // budget counted from the start, as transfer16's does.
    avc::board::LpspiBus adc;
    adc.init(reinterpret_cast<uintptr_t>(&regs), avc::board::adc_bus_timing(), clock);
    const uint16_t out[8] = {};
    uint16_t in[8] = {};
    ASSERT_TRUE(adc.start16(0, out, 8, true));
    EXPECT_FALSE(regs.TCR & avc::board::kTcrRxmsk);
    regs.RSR = 0;
    regs.RDR = 0x3ABC;
    EXPECT_TRUE(adc.finish16(in));
    for (uint16_t w : in) EXPECT_EQ(w, 0x3ABCu);
    ASSERT_TRUE(adc.start16(0, out, 8, true));
    regs.RSR = avc::board::kRsrRxEmpty;
    clock.set_step(100);
    const uint32_t started = clock.cycles();
    EXPECT_FALSE(adc.finish16(in));
    EXPECT_EQ(adc.timeouts(), 1u);
    // 2 us (1200 cycles) + 8 frames x 2 x 1016.67 ns (1219 whole cycles each) = 10952 cycles.
    const uint32_t spent = clock.cycles() - started;
    EXPECT_GE(spent, 10952u);
    EXPECT_LE(spent, 10952u + 5u * 100u);
}

}  // namespace
