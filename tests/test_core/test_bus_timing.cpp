// Bus timing against the data sheets: the LPSPI settings the board computes, checked by
// the chip models' own limits; Teensyduino's default settings (what the board ran before)
// caught by them; the LDAC pulse; a stalled bus bounded and turned into a fault; the PIT
// period arithmetic; and the consistent status read across the interrupt boundary.
#include <gtest/gtest.h>

#include <memory>

#include "avc/app/board_settings.hpp"
#include "avc/app/identifier.hpp"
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
    // Exactly at the limits (40 ns after CS rose, 100 ns low): met.
    ASSERT_TRUE(bus.transfer16(0, &word, nullptr, 1));
    chip.ldac(false, time.now_ps() + 40000);
    chip.ldac(true, time.now_ps() + 140000);
    EXPECT_EQ(chip.timing().count[Mcp4922Model::kTLs], 1u);
    EXPECT_EQ(chip.timing().count[Mcp4922Model::kTLd], 1u);
}

// A clock whose waits take no time: the driver's latch as it was before the waits.
class NoWaitClock final : public avc::hal::Clock {
public:
    uint32_t cycles() override { return 0; }
    uint32_t cycles_per_second() const override { return 600000000u; }
    void delay_ns(uint32_t) override {}
};

TEST(BusTiming, TheDriversLatchKeepsTlsAndTld) {
    // The driver itself, on the board's DAC bus timing, with its waits: no violation.
    {
        avc::native::VirtualTime time;
        Mcp4922Model chip;
        avc::native::VirtualSpiBus bus(time, avc::board::dac_bus_timing().frame, 10000);
        bus.attach(0, &chip);
        avc::native::LdacWire ldac(time, chip);
        avc::native::ManualClock clock(time);
        avc::Mcp4922 dac;
        ASSERT_TRUE(dac.init(bus, 0, ldac, clock, false));
        for (int k = 0; k < 10; ++k) ASSERT_TRUE(dac.write(static_cast<uint16_t>(100 * k), 2048));
        EXPECT_EQ(chip.timing().count[Mcp4922Model::kTLs], 0u);
        EXPECT_EQ(chip.timing().count[Mcp4922Model::kTLd], 0u);
        EXPECT_EQ(chip.latches(), 11u);  // the shutdown at init and ten writes
    }
    // The same driver with waits that take no time: every latch violates both.
    {
        avc::native::VirtualTime time;
        Mcp4922Model chip;
        avc::native::VirtualSpiBus bus(time, avc::board::dac_bus_timing().frame, 10000);
        bus.attach(0, &chip);
        avc::native::LdacWire ldac(time, chip);
        NoWaitClock clock;
        avc::Mcp4922 dac;
        dac.init(bus, 0, ldac, clock, false);
        for (int k = 0; k < 10; ++k) dac.write(static_cast<uint16_t>(100 * k), 2048);
        EXPECT_EQ(chip.timing().count[Mcp4922Model::kTLs], 11u);
        EXPECT_EQ(chip.timing().count[Mcp4922Model::kTLd], 11u);
    }
}

TEST(BusTiming, TheHighestRateCountsEveryFrameOfASample) {
    // One sample: 8 AD7928 frames (244 cycles each at 240 MHz), 2 MCP4922 words (233
    // cycles each) and the LDAC setup and pulse (45 + 110 ns): 10.23 us on the buses, then
    // 1.5 us of sample path: at most 1 / 11.73 us = 85.25 kHz, whatever the controller.
    const double bus_ns = (8.0 * 244.0 + 2.0 * 233.0) * 1e9 / 240e6 + 155.0;
    EXPECT_NEAR(static_cast<double>(avc::board::sample_bus_time_ps(8)) * 1e-3, bus_ns, 0.1);  // whole ps per edge
    EXPECT_NEAR(avc::board::highest_sample_rate_hz(8), 1e9 / (bus_ns + 1500.0), 1.0);
    EXPECT_LE(avc::board::highest_sample_rate_hz(8), 125000.0);  // below the AD7928's 1 MSPS

    // The chips in virtual time agree: a configured board at 100 kHz overruns every
    // period; at 80 kHz (24 MHz / 300) the buses leave room.
    for (const float fs : {100000.0f, 80000.0f}) {
        auto rig = std::make_unique<avc::native::VirtualBoard>();
        rig->wire();
        avc_config_t cfg = avc::default_config();
        cfg.fs_hz = fs;
        static float f[2] = {500.0f, 5000.0f};
        static float re[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {}, im[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {};
        for (float& x : re) x = 0.1f;
        const avc_table_t t{2, f, re, im};
        ASSERT_EQ(rig->controller.configure(cfg, &t, nullptr, nullptr), AVC_OK);
        avc::SampleLoopConfig lc;
        lc.fs_hz = fs;
        rig->start(lc);
        for (uint64_t k = 0; k < 200; ++k) rig->sample(k);
        if (fs > 90000.0f) {
            EXPECT_EQ(rig->loop.status().late_samples, 200u);
        } else {
            EXPECT_EQ(rig->loop.status().late_samples, 0u);
        }
        EXPECT_EQ(rig->protocol_errors(), 0u);
    }

    // And the board refuses a rate it cannot run, naming the field and its limit.
    avc_board_config_t b = avc::default_board_config();
    b.fs_hz = 100000.0f;
    avc::DeviceError e;
    EXPECT_FALSE(avc::validate_board_config(b, &e));
    EXPECT_STREQ(e.field, "fs_hz");
    // The limit stated is the fastest rate below 85.25 kHz the sample timer makes: 24 MHz / 300.
    EXPECT_EQ(e.hi, 80000.0f);
    b.fs_hz = 80000.0f;
    EXPECT_TRUE(avc::validate_board_config(b, &e));
}

TEST(BusTiming, TheBoardAcceptsOnlyRatesItsSampleTimerMakesExactly) {
    // The 24 MHz PIT divides by whole counts: 24e6 / r must be whole for fs_hz to be true.
    avc_board_config_t b = avc::default_board_config();
    avc::DeviceError e;
    for (const float fs : {20000.5f, 85000.0f, 19999.0f, 33333.0f}) {
        b.fs_hz = fs;
        EXPECT_FALSE(avc::validate_board_config(b, &e)) << fs;
        EXPECT_STREQ(e.field, "fs_hz");
        EXPECT_STREQ(e.section, "board");
    }
    for (const float fs : {1000.0f, 20000.0f, 25000.0f, 48000.0f, 62500.0f, 80000.0f}) {
        b.fs_hz = fs;
        EXPECT_TRUE(avc::validate_board_config(b, &e)) << fs;
    }
    // The fastest exact rate at most a limit, against a search over every whole rate.
    for (const double limit : {1000.0, 20000.0, 20001.5, 85251.3, 109489.0, 125000.0, 199999.0}) {
        uint32_t expected = 0;
        for (uint32_t r = static_cast<uint32_t>(limit); r >= 1; --r) {
            if (24000000u % r == 0) {
                expected = r;
                break;
            }
        }
        EXPECT_EQ(avc::board::highest_pit_rate_hz(limit), expected) << limit;
    }
    EXPECT_EQ(avc::board::highest_pit_rate_hz(0.5), 0u);
    // Above 1.33 MHz IntervalTimer's 18-count floor decides: 24 MHz / 20 is the first whole
    // rate (18 and 19 counts do not divide 24 MHz).
    EXPECT_EQ(avc::board::highest_pit_rate_hz(5.0e6), 1200000u);
    EXPECT_FALSE(avc::board::pit_makes_rate(2.0e6));  // 12 counts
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
    // The receive FIFO was flushed last, after the frame on the wire could end.
    EXPECT_EQ(regs.CR, avc::board::kCrMen | avc::board::kCrRrf);
    // It gave up at its budget: 2 us (1200 cycles) + 8 frames x 2 x 1016.67 ns (1219 whole
    // cycles each) = 10952 cycles, not earlier, and no later than a few polls after (the
    // last wait, the drain's start and this read each count one).
    const uint32_t spent = clock.cycles();
    EXPECT_GE(spent, 10952u);
    EXPECT_LE(spent, 10952u + 4u * 100u);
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

TEST(SampleLoop, ABusFaultKeepsTheOutputShutInEveryStateUntilCleared) {
    // Idle (configured, not enabled) and unconfigured: the DAC holds V_DC or nothing,
    // and a stalled ADC bus must shut it down and keep it down, not re-open it each sample.
    for (const bool configured : {true, false}) {
        auto rig = std::make_unique<avc::native::VirtualBoard>();
        rig->wire();
        avc_config_t cfg = avc::default_config();
        static float f[2] = {500.0f, 5000.0f};
        static float re[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {}, im[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {};
        for (float& x : re) x = 0.1f;
        const avc_table_t t{2, f, re, im};
        if (configured) {
            ASSERT_EQ(rig->controller.configure(cfg, &t, nullptr, nullptr), AVC_OK);
        }
        rig->start(avc::SampleLoopConfig{});
        for (uint32_t k = 0; k < 100; ++k) rig->sample(k);
        EXPECT_EQ(rig->dac_chip.active(0), configured);  // V_DC while idle, shut when unconfigured
        rig->adc_bus.set_stalled(true);
        rig->sample(100);
        rig->adc_bus.set_stalled(false);
        const uint32_t words = rig->dac_chip.words();
        for (uint32_t k = 101; k < 300; ++k) rig->sample(k);
        EXPECT_FALSE(rig->dac_chip.active(0));
        EXPECT_EQ(rig->dac_chip.words(), words);  // nothing written since the fault
        EXPECT_TRUE(rig->loop.status().bus_fault);
        avc_status_t st;
        rig->controller.status(&st);
        EXPECT_TRUE(st.faults & AVC_FAULT_BUS);
        if (configured) {
            // Enabling does not repair a bus: the controller faults at once.
            rig->controller.enable();
            rig->sample(300);
            rig->controller.status(&st);
            EXPECT_EQ(st.state, AVC_STATE_FAULTED);
            EXPECT_FALSE(rig->dac_chip.active(0));
        }
        // Cleared: the idle output comes back.
        ASSERT_TRUE(rig->loop.post_action(avc::SampleLoop::kClearFaults));
        if (configured) rig->controller.disable();
        for (uint32_t k = 301; k < 310; ++k) rig->sample(k);
        EXPECT_FALSE(rig->loop.status().bus_fault);
        EXPECT_EQ(rig->dac_chip.active(0), configured);
    }
}

TEST(SampleLoop, ADacStallDuringAnIdentificationAbortsIt) {
    auto rig = std::make_unique<avc::native::VirtualBoard>();
    rig->wire();
    rig->start(avc::SampleLoopConfig{});
    avc::Identifier identifier;
    static avc::PathTable table;
    avc_msg_ident_t r{};
    r.n_actuators = 1;
    r.n_points = 4;
    r.f_start_hz = 200.0f;
    r.f_stop_hz = 2000.0f;
    r.amplitude_v = 1.0f;
    r.settle_s = 0.01f;
    r.measure_s = 0.05f;
    r.v_dc = 50.0f;
    r.amp_gain = 40.0f;
    r.dac_vref = 2.5f;
    avc::DeviceError e;
    ASSERT_EQ(identifier.start(r, 8, 20000.0f, table, &e), AVC_LINK_OK);
    rig->loop.attach_identifier(&identifier);
    for (uint32_t k = 0; k < 200; ++k) rig->sample(k);
    ASSERT_EQ(identifier.state(), AVC_IDENT_RUNNING);
    ASSERT_TRUE(rig->dac_chip.active(0));
    rig->dac_bus.set_stalled(true);
    rig->sample(200);
    rig->dac_bus.set_stalled(false);
    for (uint32_t k = 201; k < 300; ++k) rig->sample(k);
    EXPECT_EQ(identifier.state(), AVC_IDENT_ABORTED);
    EXPECT_TRUE(rig->loop.status().bus_fault);
    avc_status_t st;
    rig->controller.status(&st);
    EXPECT_TRUE(st.faults & AVC_FAULT_BUS);  // latched although no controller is configured
    EXPECT_FALSE(rig->dac_chip.active(0));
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
TEST(SampleLoop, AReadThatAnInterruptCutsIsTakenAgain) {
    // On the board the interrupt runs to its end inside the main loop's copy. Here the
    // copy itself runs a sample between its two halves, the first time only: the pair it
    // took is torn (the sample counts disagree), and read_consistent must take it again.
    auto rig = std::make_unique<avc::native::VirtualBoard>();
    rig->wire();
    avc_config_t cfg = avc::default_config();
    static float f[2] = {500.0f, 5000.0f};
    static float re[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {}, im[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {};
    for (float& x : re) x = 0.1f;
    const avc_table_t t{2, f, re, im};
    ASSERT_EQ(rig->controller.configure(cfg, &t, nullptr, nullptr), AVC_OK);
    rig->start(avc::SampleLoopConfig{});
    for (uint64_t k = 0; k < 10; ++k) rig->sample(k);
    int copies = 0;
    uint64_t next = 10;
    auto copy_cut_once = [&](avc::SampleLoopStatus* ls, avc_status_t* cs) {
        ++copies;
        *ls = rig->loop.status();
        if (copies == 1) rig->sample(next++);  // the interrupt, between the two halves
        rig->controller.status(cs);
    };
    // Without the sequence check the pair is torn: the test can see what it guards against.
    avc::SampleLoopStatus ls{};
    avc_status_t cs{};
    copy_cut_once(&ls, &cs);
    EXPECT_NE(cs.samples, ls.samples);
    copies = 0;
    rig->loop.read_consistent([&] { copy_cut_once(&ls, &cs); });
    EXPECT_EQ(copies, 2);
    EXPECT_EQ(cs.samples, ls.samples);
    EXPECT_EQ(ls.samples, static_cast<uint64_t>(ls.last_tick) + 1u);
    EXPECT_EQ(ls.samples, 12u);
}

}  // namespace
