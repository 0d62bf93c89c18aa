// Bus timing against the data sheets: the LPSPI settings the board computes, checked by
// the chip models' own limits; Teensyduino's default settings (what the board ran before)
// caught by them; the LDAC pulse; a stalled bus bounded and turned into a fault; the PIT
// period arithmetic; and the consistent status read across the interrupt boundary.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <thread>

#include "avc/native/virtual_board.hpp"
#include "board_timing.hpp"
#include "lpspi_bus.hpp"
#include "pit_timing.hpp"

namespace {

using avc::native::Ad7928Model;
using avc::native::Mcp4922Model;

constexpr uint32_t kClock = avc::board::kLpspiClockHz;

// What Teensyduino's SPI library programs for a 20 MHz request at the 240 MHz LPSPI clock
// (SPI.cpp: d = 12, SCKDIV = d - 2, DBT = PCSSCK = SCKDIV / 2, SCKPCS = 0, PRESCALE 0).
avc::hal::SpiFrameTiming teensyduino_20mhz(uint8_t mode) {
    return avc::board::lpspi_frame_timing(kClock, mode, 0, 10, 5, 0, 5);
}

struct Chips {
    avc::native::VirtualTime time;
    Ad7928Model adc_chip;
    Mcp4922Model dac_chip;
    avc::native::VirtualSpiBus adc_bus;
    avc::native::VirtualSpiBus dac_bus;
    avc::native::LdacWire ldac{time, dac_chip};
    avc::native::ManualClock clock{time};
    avc::Ad7928 adc;
    avc::Mcp4922 dac;
    Chips(const avc::hal::SpiFrameTiming& adc_t, const avc::hal::SpiFrameTiming& dac_t)
        : adc_bus(time, adc_t, avc::board::kLpspiInputSetupNs * 1000u),
          dac_bus(time, dac_t, avc::board::kLpspiInputSetupNs * 1000u) {
        adc_bus.attach(0, &adc_chip);
        dac_bus.attach(0, &dac_chip);
        adc.init(adc_bus, 0, 8, avc::Ad7928Addressing::kExplicit);
        dac.init(dac_bus, 0, ldac, clock, false);
    }
    void samples(int n) {
        uint16_t codes[8];
        for (int k = 0; k < n; ++k) {
            adc.read(codes);
            dac.write(static_cast<uint16_t>(k & 4095), 2048);
        }
    }
};

TEST(BusTiming, BoardSettingsAreTheHandComputedOnes) {
    // AD7928 at 240 MHz (4.1667 ns per cycle), every minimum + 5 ns:
    //  SCK: t4 40 + setup 10 + 5 = 55 ns -> 14 cycles (58.3 ns, 17.1 MHz), even;
    //  lead: t3 35 + 10 + 5 = 50 ns -> 12 cycles; t11 20 + 5 = 25 ns <= half a period (29.2 ns)
    //  -> SCKPCS + 1 = 1; CS high: tQUIET 50 + 5 = 55 ns -> 14 cycles (DBT 12);
    //  frame 12 + 15 x 14 + 7 + 1 + 14 = 244 cycles = 1016.7 ns >= 1 us (1 MSPS).
    const avc::board::LpspiTiming a = avc::board::adc_bus_timing();
    ASSERT_TRUE(a.ok);
    EXPECT_EQ(a.prescale, 0);
    EXPECT_EQ(a.sckdiv, 12);
    EXPECT_EQ(a.pcssck, 11);
    EXPECT_EQ(a.sckpcs, 0);
    EXPECT_EQ(a.dbt, 12);
    EXPECT_NEAR(static_cast<double>(avc::hal::frame_period_ps(a.frame)), 244 * 1e12 / 240e6, 10.0);
    // MCP4922: SCK 50 + 5 -> 14 cycles; tSU 15 + 5 = 20 ns -> 5 cycles (PCSSCK 4); tCHS 20 ns
    // within half a period -> SCKPCS 0; tIDLE 40 + 5 = 45 ns -> 11 cycles less SCKPCS + 1 ->
    // 10 cycles of CS high (DBT 8); frame 5 + 210 + 7 + 1 + 10 = 233 cycles = 970.8 ns.
    const avc::board::LpspiTiming d = avc::board::dac_bus_timing();
    ASSERT_TRUE(d.ok);
    EXPECT_EQ(d.sckdiv, 12);
    EXPECT_EQ(d.pcssck, 4);
    EXPECT_EQ(d.sckpcs, 0);
    EXPECT_EQ(d.dbt, 8);
    EXPECT_NEAR(static_cast<double>(avc::hal::frame_period_ps(d.frame)), 233 * 1e12 / 240e6, 10.0);
}

TEST(BusTiming, BoardSettingsMeetEveryDataSheetParameter) {
    Chips c(avc::board::adc_bus_timing().frame, avc::board::dac_bus_timing().frame);
    c.samples(2000);
    for (int p = 0; p < Ad7928Model::kParams; ++p) EXPECT_EQ(c.adc_chip.timing().count[p], 0u) << "AD7928 param " << p;
    for (int p = 0; p < Mcp4922Model::kParams; ++p) EXPECT_EQ(c.dac_chip.timing().count[p], 0u) << "MCP4922 param " << p;
    EXPECT_EQ(c.adc_chip.protocol_errors(), 0u);
    EXPECT_EQ(c.dac_chip.protocol_errors(), 0u);
}

TEST(BusTiming, TeensyduinoDefaultsViolateTheDataSheets) {
    // The settings the board ran with before: CS high 29 ns, first edge 25 ns after CS
    // falls, 858 ns per conversion (1.17 MSPS), and on the DAC bus 33 ns of SCK idle.
    Chips c(teensyduino_20mhz(2), teensyduino_20mhz(0));
    const int n = 100;
    c.samples(n);
    const auto& a = c.adc_chip.timing().count;
    const int conversions = 3 + 8 * n;  // init (2 dummies, control word) and the reads
    // Back-to-back frames (within init's two dummies and within each 8-frame read) are too
    // close; the DAC traffic between reads leaves room before each read's first frame.
    const uint32_t back_to_back = 1 + 7 * n;
    EXPECT_EQ(a[Ad7928Model::kQuiet], back_to_back + 1);  // the control word follows the dummies at once too
    EXPECT_EQ(a[Ad7928Model::kThroughput], back_to_back + 1);
    EXPECT_EQ(a[Ad7928Model::kT3], static_cast<uint32_t>(conversions));  // every leading zero read floating
    EXPECT_EQ(a[Ad7928Model::kT4], 0u);  // 50 ns = 40 ns + 10 ns setup: no margin, but met
    EXPECT_EQ(a[Ad7928Model::kFsclk], 0u);
    // Two DAC words per write (and the shutdown at init): SCK idle 33 ns < tIDLE 40 ns.
    EXPECT_EQ(c.dac_chip.timing().count[Mcp4922Model::kTIdle], static_cast<uint32_t>(n + 1));
    EXPECT_EQ(c.dac_chip.timing().count[Mcp4922Model::kTLd], 0u);  // the driver's pulse is right
}

TEST(BusTiming, LdacTimingIsCheckedFromTheChipSelectRise) {
    avc::native::VirtualTime time;
    Mcp4922Model chip;
    avc::native::VirtualSpiBus bus(time, avc::board::dac_bus_timing().frame, 10000);
    bus.attach(0, &chip);
    const uint16_t word = avc::Mcp4922::command(0, 100, false, true);
    ASSERT_TRUE(bus.transfer16(0, &word, nullptr, 1));
    // The old latch: LDAC low at once after the transfer, high again two writes later.
    chip.ldac(false, time.now_ps());
    chip.ldac(true, time.now_ps() + 20000);
    EXPECT_EQ(chip.timing().count[Mcp4922Model::kTLs], 1u);
    EXPECT_EQ(chip.timing().count[Mcp4922Model::kTLd], 1u);
    // The driver's latch: 40 ns after CS rose, 100 ns low.
    ASSERT_TRUE(bus.transfer16(0, &word, nullptr, 1));
    chip.ldac(false, time.now_ps() + 40000);
    chip.ldac(true, time.now_ps() + 140000);
    EXPECT_EQ(chip.timing().count[Mcp4922Model::kTLs], 1u);
    EXPECT_EQ(chip.timing().count[Mcp4922Model::kTLd], 1u);
}

TEST(BusTiming, HighestEightChannelRateFollowsFromTheFramePeriod) {
    // 8 conversions per sample back to back: the bus alone allows 1 / (8 x 1016.7 ns).
    const double frame_s = static_cast<double>(avc::hal::frame_period_ps(avc::board::adc_bus_timing().frame)) * 1e-12;
    const double max_rate = 1.0 / (8.0 * frame_s);
    EXPECT_NEAR(max_rate, 122951.0, 1.0);
    EXPECT_GE(max_rate, 100000.0);  // the acquisition target
    EXPECT_LE(max_rate, 125000.0);  // never above the AD7928's 1 MSPS
}

// A stalled LPSPI: RX never fills. The board's bus gives up within its budget.
TEST(LpspiBus, AStalledBusTimesOutInsteadOfHanging) {
    alignas(8) static avc::board::LpspiRegisters regs{};
    avc::native::VirtualTime time;
    avc::native::ManualClock clock(time);
    avc::board::LpspiBus bus;
    bus.init(reinterpret_cast<uintptr_t>(&regs), avc::board::adc_bus_timing(), clock);
    EXPECT_EQ(regs.CCR, avc::board::lpspi_ccr(avc::board::adc_bus_timing()));
    EXPECT_EQ(regs.CFGR1, avc::board::kCfgr1Master | avc::board::kCfgr1Sample);
    regs.RSR = avc::board::kRsrRxEmpty;  // nothing ever arrives
    regs.CR = 0;
    clock.set_step(100);                 // each poll of the counter: 100 cycles pass
    uint16_t out[8] = {};
    uint16_t in[8] = {};
    EXPECT_FALSE(bus.transfer16(0, out, in, 8));
    EXPECT_EQ(bus.timeouts(), 1u);
    // The FIFOs were flushed for the next transfer.
    EXPECT_EQ(regs.CR, avc::board::kCrMen | avc::board::kCrRtf | avc::board::kCrRrf);
    // It gave up at its budget: 2 us (1200 cycles) + 8 frames x 2 x 1016.7 ns (8 x 1220
    // cycles) = 10960 cycles, not earlier, and no later than a few polls after.
    const uint32_t spent = clock.cycles();
    EXPECT_GE(spent, 10960u);
    EXPECT_LE(spent, 10960u + 3u * 100u);
}

TEST(SampleLoop, AStalledAdcBusShutsTheOutputDownWithAFault) {
    auto rig = std::make_unique<avc::native::VirtualBoard>();
    rig->wire();
    avc_config_t cfg = avc::default_config();
    static float f[2] = {500.0f, 5000.0f};
    static float re[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {}, im[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {};
    for (float& x : re) x = 0.1f;
    const avc_table_t t{2, f, re, im};
    ASSERT_EQ(rig->controller.configure(cfg, &t, nullptr, nullptr), AVC_OK);
    rig->controller.enable();
    rig->start(avc::SampleLoopConfig{});
    for (uint32_t k = 0; k < 1000; ++k) rig->sample(k);
    ASSERT_TRUE(rig->dac_chip.active(0));
    rig->adc_bus.set_stalled(true);
    rig->sample(1000);
    avc_status_t st;
    rig->controller.status(&st);
    EXPECT_EQ(st.state, AVC_STATE_FAULTED);
    EXPECT_TRUE(st.faults & AVC_FAULT_BUS);
    EXPECT_FALSE(rig->dac_chip.active(0));  // shut down at once, no fade
    EXPECT_EQ(rig->loop.status().bus_timeouts, 1u);
    EXPECT_EQ(rig->adc.bus_timeouts(), 1u);
    avc::SampleRecord r{};
    while (rig->queue.pop(r)) {
    }
    EXPECT_EQ(r.bad_channels, 0xFFu);  // the sample is kept, every channel flagged
    // The bus recovers: acquisition goes on, the fault stays latched until cleared.
    rig->adc_bus.set_stalled(false);
    for (uint32_t k = 1001; k < 1100; ++k) rig->sample(k);
    rig->controller.status(&st);
    EXPECT_EQ(st.state, AVC_STATE_FAULTED);
    EXPECT_EQ(rig->loop.status().bus_timeouts, 1u);
}

TEST(SampleLoop, AStalledDacBusFaultsTheController) {
    auto rig = std::make_unique<avc::native::VirtualBoard>();
    rig->wire();
    avc_config_t cfg = avc::default_config();
    static float f[2] = {500.0f, 5000.0f};
    static float re[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {}, im[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {};
    for (float& x : re) x = 0.1f;
    const avc_table_t t{2, f, re, im};
    ASSERT_EQ(rig->controller.configure(cfg, &t, nullptr, nullptr), AVC_OK);
    rig->controller.enable();
    rig->start(avc::SampleLoopConfig{});
    for (uint32_t k = 0; k < 100; ++k) rig->sample(k);
    rig->dac_bus.set_stalled(true);
    rig->sample(100);
    avc_status_t st;
    rig->controller.status(&st);
    EXPECT_TRUE(st.faults & AVC_FAULT_BUS);
    EXPECT_EQ(st.state, AVC_STATE_FAULTED);
    EXPECT_GE(rig->dac.bus_timeouts(), 1u);
}

// The PIT: the rate must divide 24 MHz; the DWT period is the programmed count times
// F_CPU / 24 MHz, kept exact, so interrupts that arrive exactly on time never look late.
TEST(PitTiming, RatesThatDoNotDivideTheTimerClockAreRefused) {
    EXPECT_TRUE(avc::board::pit_schedule(24000000u, 600000000u, 20000u).ok);
    EXPECT_EQ(avc::board::pit_schedule(24000000u, 600000000u, 20000u).counts, 1200u);
    EXPECT_TRUE(avc::board::pit_schedule(24000000u, 600000000u, 100000u).ok);
    EXPECT_FALSE(avc::board::pit_schedule(24000000u, 600000000u, 44100u).ok);  // 544.2 counts
    EXPECT_FALSE(avc::board::pit_schedule(24000000u, 600000000u, 7000u).ok);   // 3428.6 counts
    EXPECT_FALSE(avc::board::pit_schedule(24000000u, 600000000u, 0u).ok);
}

TEST(PitTiming, OnTimeInterruptsNeverCountAsMissedWhateverTheCpuClock) {
    // 64 kHz is 375 PIT counts; at 396 MHz that is 6187.5 CPU cycles, which F_CPU / fs
    // truncates to 6187: half a cycle of drift per period, a false missed tick after
    // about 3000 periods.
    for (uint32_t cpu : {600000000u, 396000000u, 528000000u, 816000000u}) {
        for (uint32_t rate : {20000u, 64000u, 100000u}) {
            const avc::board::PitSchedule s = avc::board::pit_schedule(24000000u, cpu, rate);
            ASSERT_TRUE(s.ok);
            avc::board::TickCounter ticks;
            const uint32_t t0 = 123456789u;
            ticks.start(s, t0);
            uint32_t last = 0;
            for (uint64_t k = 1; k <= 1000000; ++k) {
                // The k-th interrupt, to the nearest cycle of the real period.
                const uint64_t exact_x2 = 2ull * k * s.counts * cpu / 24000000ull;
                const uint32_t now = t0 + static_cast<uint32_t>((exact_x2 + 1) / 2);
                const uint32_t tick = ticks.on_interrupt(now);
                ASSERT_EQ(tick, last + 1) << "cpu " << cpu << " rate " << rate << " period " << k;
                last = tick;
            }
        }
    }
}

TEST(PitTiming, AMissedInterruptShowsAsAJump) {
    const avc::board::PitSchedule s = avc::board::pit_schedule(24000000u, 600000000u, 20000u);
    avc::board::TickCounter ticks;
    ticks.start(s, 0);
    EXPECT_EQ(ticks.on_interrupt(30000), 1u);
    EXPECT_EQ(ticks.on_interrupt(60000), 2u);
    EXPECT_EQ(ticks.on_interrupt(120000 + 500), 4u);  // period 3 never fired
    EXPECT_EQ(ticks.on_interrupt(150000), 5u);
}

// The main loop's status read while the interrupt runs: with the sample's sequence count
// every copy is of one sample (samples == last tick + 1, and the controller agrees).
TEST(SampleLoop, StatusReadsAreConsistentWhileTheInterruptRuns) {
    auto rig = std::make_unique<avc::native::VirtualBoard>();
    rig->wire();
    avc_config_t cfg = avc::default_config();
    static float f[2] = {500.0f, 5000.0f};
    static float re[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {}, im[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {};
    for (float& x : re) x = 0.1f;
    const avc_table_t t{2, f, re, im};
    ASSERT_EQ(rig->controller.configure(cfg, &t, nullptr, nullptr), AVC_OK);
    rig->start(avc::SampleLoopConfig{});
    std::atomic<bool> stop{false};
    std::thread interrupt([&] {
        avc::SampleRecord r;
        for (uint32_t k = 0; !stop.load(std::memory_order_relaxed); ++k) {
            rig->loop.on_sample(k);
            while (rig->queue.pop(r)) {
            }
            // Idle time between interrupts, as on the board (the sample path is a fraction
            // of the period); without it the reader could never find a quiet moment.
            const auto until = std::chrono::steady_clock::now() + std::chrono::microseconds(2);
            while (std::chrono::steady_clock::now() < until) {
            }
        }
    });
    uint32_t torn = 0;
    uint32_t reads = 0;
    for (; reads < 200000; ++reads) {
        avc::SampleLoopStatus ls{};
        avc_status_t cs{};
        rig->loop.read_consistent([&] {
            ls = rig->loop.status();
            rig->controller.status(&cs);
        });
        if (ls.samples == 0) continue;
        if (ls.samples != static_cast<uint64_t>(ls.last_tick) + 1u || cs.samples != ls.samples) ++torn;
    }
    stop.store(true);
    interrupt.join();
    EXPECT_EQ(torn, 0u) << "of " << reads << " reads";
}

}  // namespace
