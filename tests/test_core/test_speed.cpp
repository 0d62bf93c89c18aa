// Speed sources: CAN signals decoded against hand-computed values (Intel and Motorola byte
// order, signed, scaled, across byte boundaries), and the tracker against analytic speed
// profiles: tachometer edges from the exact shaft angle of a constant-acceleration ramp,
// CAN frames quantised to the signal's resolution and aged by a latency, glitches,
// missing pulses, jumps and silence.
#include <gtest/gtest.h>

#include <math.h>

#include <memory>

#include "avc/app/board_settings.hpp"
#include "avc/app/can_signal.hpp"
#include "avc/app/speed_tracker.hpp"
#include "avc/native/virtual_speed.hpp"
#include "flexcan_bus.hpp"
#include "gpt_capture.hpp"

namespace {

avc_can_signal_t signal(uint8_t order, uint8_t start, uint8_t length, bool is_signed = false, float scale = 1.0f,
                        float offset = 0.0f) {
    avc_can_signal_t s{};
    s.frame_id = 0x123;
    s.dlc = 8;
    s.start_bit = start;
    s.length = length;
    s.byte_order = order;
    s.is_signed = is_signed ? 1 : 0;
    s.scale = scale;
    s.offset = offset;
    s.enabled = 1;
    return s;
}

int64_t raw_of(const avc_can_signal_t& s, std::initializer_list<uint8_t> bytes, uint8_t dlc = 8) {
    uint8_t data[8] = {};
    int i = 0;
    for (uint8_t b : bytes) data[i++] = b;
    int64_t raw = 0;
    EXPECT_TRUE(avc::can_signal_raw(s, data, dlc, &raw));
    return raw;
}

TEST(CanSignal, IntelSignalsReadLeastSignificantByteFirst) {
    // 16 bits from bit 8: bytes 1 and 2, 0x1234 = 4660, x 0.25 = 1165 1/min.
    const avc_can_signal_t speed = signal(AVC_CAN_INTEL, 8, 16, false, 0.25f);
    EXPECT_EQ(raw_of(speed, {0x00, 0x34, 0x12}), 0x1234);
    uint8_t data[8] = {0x00, 0x34, 0x12};
    float v = 0.0f;
    ASSERT_TRUE(avc::can_signal_value(speed, data, 8, &v));
    EXPECT_FLOAT_EQ(v, 1165.0f);
    // 12 bits from bit 4, across the byte boundary: the high nibble of byte 0, then byte 1.
    const avc_can_signal_t cross = signal(AVC_CAN_INTEL, 4, 12, true, 0.5f, 10.0f);
    EXPECT_EQ(raw_of(cross, {0xF0, 0xFF}), -1);            // 0xFFF signed
    EXPECT_EQ(raw_of(cross, {0x30, 0x80}), 0x803 - 4096);  // 0x803 = -2045
    uint8_t minus_one[8] = {0xF0, 0xFF};
    ASSERT_TRUE(avc::can_signal_value(cross, minus_one, 8, &v));
    EXPECT_FLOAT_EQ(v, 9.5f);  // -1 x 0.5 + 10
}

TEST(CanSignal, MotorolaSignalsStartAtTheirMostSignificantBit) {
    // Start bit 7 (byte 0's top bit), 16 bits: byte 0 then byte 1.
    EXPECT_EQ(raw_of(signal(AVC_CAN_MOTOROLA, 7, 16), {0x12, 0x34}), 0x1234);
    // Start bit 3, 12 bits: byte 0 bits 3..0, then byte 1 bits 7..0.
    EXPECT_EQ(raw_of(signal(AVC_CAN_MOTOROLA, 3, 12), {0x0A, 0xBC}), 0xABC);
    // Signed 8 bits in byte 2 (start bit 23).
    EXPECT_EQ(raw_of(signal(AVC_CAN_MOTOROLA, 23, 8, true), {0, 0, 0xFE}), -2);
    // 4 bits in the middle of a byte: start bit 13 = byte 1 bits 5..2.
    EXPECT_EQ(raw_of(signal(AVC_CAN_MOTOROLA, 13, 4), {0, 0x24}), 0x9);
}

TEST(CanSignal, ASignalOutsideItsFrameIsRefused) {
    const char* field = nullptr;
    EXPECT_FALSE(avc::can_signal_valid(signal(AVC_CAN_INTEL, 60, 8), &field));  // bits 60..67
    EXPECT_STREQ(field, "start_bit");
    avc_can_signal_t short_frame = signal(AVC_CAN_INTEL, 16, 16);
    short_frame.dlc = 3;  // bits 16..31 need 4 bytes
    EXPECT_FALSE(avc::can_signal_valid(short_frame, &field));
    avc_can_signal_t motorola_off = signal(AVC_CAN_MOTOROLA, 56, 16);  // walks past byte 7
    EXPECT_FALSE(avc::can_signal_valid(motorola_off, &field));
    avc_can_signal_t id = signal(AVC_CAN_INTEL, 0, 8);
    id.frame_id = 0x800;  // 12 bits in an 11-bit identifier
    EXPECT_FALSE(avc::can_signal_valid(id, &field));
    EXPECT_STREQ(field, "frame_id");
    id.extended = 1;
    EXPECT_TRUE(avc::can_signal_valid(id, &field));
    avc_can_signal_t scale = signal(AVC_CAN_INTEL, 0, 8, false, 0.0f);
    EXPECT_FALSE(avc::can_signal_valid(scale, &field));
    EXPECT_STREQ(field, "scale");
    uint8_t data[8] = {};
    int64_t raw = 0;
    EXPECT_FALSE(avc::can_signal_raw(signal(AVC_CAN_INTEL, 16, 16), data, 3, &raw));  // a short frame
}

// The tracker on the native speed inputs, advanced in virtual time.
struct SpeedRig {
    avc::native::VirtualTime time;
    avc::native::VirtualTimebase timebase{time};
    avc::native::VirtualEdgeCapture tach;
    avc::native::VirtualCanBus can;
    avc::SpeedTracker tracker;
    avc_speed_config_t cfg = avc::default_board_config().speed;
    avc_gearbox_t gearbox{};

    SpeedRig() {
        gearbox.n_gears = 6;
        for (int i = 0; i < 6; ++i) {
            gearbox.pinion_teeth[i] = 20.0f + static_cast<float>(i);
            gearbox.wheel_teeth[i] = 40.0f - static_cast<float>(i);
        }
        gearbox.final_pinion_teeth = 17.0f;
        gearbox.final_wheel_teeth = 71.0f;
    }
    void start(uint32_t source) {
        cfg.source = source;
        const char* field = nullptr;
        ASSERT_TRUE(tracker.init(cfg, gearbox, avc::SpeedInputs{&timebase, &tach, &can}, &field));
    }
    // Runs the sample interrupt's update at 20 kHz until t_s.
    void run_until(double t_s) {
        const uint64_t end = static_cast<uint64_t>(t_s * 1e12);
        while (time.now_ps() + 50000000ull <= end) {
            time.advance_ps(50000000ull);
            tach.deliver(time.now_ps());
            can.deliver(time.now_ps());
            tracker.update();
        }
    }
};

// Shaft angle in revolutions of a ramp from rpm0 at rate rpm/s, and its inverse.
double ramp_rpm(double rpm0, double rate, double t) { return rpm0 + rate * t; }
double edge_time(double rpm0, double rate, double revolutions) {
    const double v0 = rpm0 / 60.0, a = rate / 60.0;
    return a == 0.0 ? revolutions / v0 : (-v0 + sqrt(v0 * v0 + 2.0 * a * revolutions)) / a;
}

TEST(SpeedTracker, TachometerEdgesOfARunUpGiveTheRampWithoutLag) {
    // 1 pulse per revolution, 1000 to 5000 1/min in 90 s (44.4 1/min per s).
    for (const float ppr : {1.0f, 60.0f}) {
        auto rig = std::make_unique<SpeedRig>();
        rig->cfg.tach_pulses_per_rev = ppr;
        rig->start(AVC_SPEED_TACH);
        const double rpm0 = 1000.0, rate = 4000.0 / 90.0;
        int k = 1;
        for (; edge_time(rpm0, rate, k / ppr) < 20.0; ++k) {
            ASSERT_TRUE(rig->tach.schedule(static_cast<uint64_t>(edge_time(rpm0, rate, k / ppr) * 1e12)));
            if (rig->tach.pending() > 4000) {
                rig->run_until(edge_time(rpm0, rate, (k - 2000) / ppr));
            }
        }
        double worst = 0.0;
        for (double t = 2.0; t < 19.9; t += 0.0371) {
            rig->run_until(t);
            ASSERT_TRUE(rig->tracker.valid());
            const double now = static_cast<double>(rig->time.now_ps()) * 1e-12;
            worst = fmax(worst, fabs(rig->tracker.rpm_now() - ramp_rpm(rpm0, rate, now)));
        }
        // The 24 MHz stamps are the only error: 42 ns on a 60 ms interval (1 ppr) is
        // 0.0007 1/min; on 60 ppr's 1 ms, 0.04 1/min.
        EXPECT_LT(worst, ppr > 1.0f ? 0.1 : 0.01) << "ppr " << ppr;
        avc_speed_status_t st{};
        rig->tracker.status(&st);
        EXPECT_EQ(st.glitches + st.missing + st.jumps + st.lost, 0u);
        EXPECT_NEAR(st.rate_rpm_s, rate, ppr > 1.0f ? 5.0 : 1.0);
    }
}

TEST(SpeedTracker, GlitchesAreIgnoredAndMissingPulsesCounted) {
    auto rig = std::make_unique<SpeedRig>();
    rig->cfg.tach_pulses_per_rev = 60.0f;
    rig->start(AVC_SPEED_TACH);
    // 3000 1/min, 60 pulses: an edge every 1/3000 s. Pulse 500 never comes; a bounce
    // follows pulse 700 after a tenth of the interval.
    const double interval = 60.0 / 3000.0 / 60.0;
    for (int k = 1; k < 1200; ++k) {
        if (k == 500) continue;
        ASSERT_TRUE(rig->tach.schedule(static_cast<uint64_t>(k * interval * 1e12)));
        if (k == 700) {
            ASSERT_TRUE(rig->tach.schedule(static_cast<uint64_t>((k + 0.1) * interval * 1e12)));
        }
    }
    rig->run_until(1199 * interval);
    avc_speed_status_t st{};
    rig->tracker.status(&st);
    EXPECT_EQ(st.missing, 1u);
    EXPECT_EQ(st.glitches, 1u);
    EXPECT_EQ(st.jumps, 0u);
    EXPECT_TRUE(rig->tracker.valid());
    EXPECT_NEAR(rig->tracker.rpm_now(), 3000.0f, 0.5f);
}

TEST(SpeedTracker, AMissingToothWheelKeepsItsSpeed) {
    // 60 - 2 teeth: 58 edges a revolution, then a gap of three intervals.
    auto rig = std::make_unique<SpeedRig>();
    rig->cfg.tach_pulses_per_rev = 60.0f;
    rig->start(AVC_SPEED_TACH);
    const double interval = 60.0 / 2400.0 / 60.0;
    int scheduled = 0;
    for (int k = 1; k < 60 * 40; ++k) {
        if (k % 60 == 58 || k % 60 == 59) continue;
        ASSERT_TRUE(rig->tach.schedule(static_cast<uint64_t>(k * interval * 1e12)));
        ++scheduled;
    }
    double worst = 0.0;
    for (double t = 0.1; t < 60 * 39 * interval; t += 0.0013) {
        rig->run_until(t);
        worst = fmax(worst, fabs(rig->tracker.rpm_now() - 2400.0));
    }
    avc_speed_status_t st{};
    rig->tracker.status(&st);
    EXPECT_EQ(st.jumps, 0u);
    EXPECT_GE(st.missing, 2u * 37u);
    EXPECT_LT(worst, 1.0);
}

TEST(SpeedTracker, SilenceLosesTheSourceOnceAndEdgesBringItBack) {
    auto rig = std::make_unique<SpeedRig>();
    rig->cfg.timeout_s = 0.25f;
    rig->start(AVC_SPEED_TACH);
    const double interval = 60.0 / 3000.0;  // 1 ppr at 3000 1/min
    for (int k = 1; k <= 50; ++k) ASSERT_TRUE(rig->tach.schedule(static_cast<uint64_t>(k * interval * 1e12)));
    rig->run_until(50 * interval + 0.2);
    EXPECT_TRUE(rig->tracker.valid());
    EXPECT_FALSE(rig->tracker.take_lost());
    rig->run_until(50 * interval + 0.26);  // 0.25 s after the last edge
    EXPECT_FALSE(rig->tracker.valid());
    EXPECT_TRUE(rig->tracker.take_lost());
    EXPECT_FALSE(rig->tracker.take_lost());  // once per loss
    for (int k = 1; k <= 10; ++k) {
        ASSERT_TRUE(rig->tach.schedule(static_cast<uint64_t>((2.0 + k * interval) * 1e12)));
    }
    rig->run_until(2.0 + 10 * interval + 0.001);
    EXPECT_TRUE(rig->tracker.valid());
    EXPECT_NEAR(rig->tracker.rpm_now(), 3000.0f, 0.01f);
}

avc::hal::CanFrame speed_frame(const avc_can_signal_t& s, double rpm, uint8_t gear = 0) {
    avc::hal::CanFrame f{};
    f.id = s.frame_id;
    f.dlc = s.dlc;
    const uint32_t raw = static_cast<uint32_t>(lround(rpm / static_cast<double>(s.scale)));
    f.data[0] = static_cast<uint8_t>(raw);
    f.data[1] = static_cast<uint8_t>(raw >> 8);
    f.data[2] = gear;
    return f;
}

TEST(SpeedTracker, CanFramesOfARampAreFollowedThroughTheirLatency) {
    // The default layout: speed 16 bits Intel from bit 0 at 0.25 1/min, gear 4 bits from 16.
    auto rig = std::make_unique<SpeedRig>();
    rig->cfg.can_gear.enabled = 1;
    rig->cfg.can_latency_s = 0.002f;
    rig->start(AVC_SPEED_CAN);
    const double rpm0 = 1000.0, rate = 4000.0 / 90.0;
    // 100 frames a second, each carrying the speed of 2 ms before it arrived, quantised;
    // a foreign frame and a frame of our id with another length in between.
    for (int k = 1; k < 1000; ++k) {
        const double arrive = k * 0.01;
        ASSERT_TRUE(rig->can.schedule(static_cast<uint64_t>(arrive * 1e12),
                                      speed_frame(rig->cfg.can_speed, ramp_rpm(rpm0, rate, arrive - 0.002), 3)));
        if (k % 100 == 50) {
            avc::hal::CanFrame other{};
            other.id = 0x7FF;
            other.dlc = 8;
            ASSERT_TRUE(rig->can.schedule(static_cast<uint64_t>((arrive + 0.003) * 1e12), other));
            avc::hal::CanFrame short_frame = speed_frame(rig->cfg.can_speed, 9999.0);
            short_frame.dlc = 4;
            ASSERT_TRUE(rig->can.schedule(static_cast<uint64_t>((arrive + 0.004) * 1e12), short_frame));
        }
    }
    double worst = 0.0;
    for (double t = 1.0; t < 9.9; t += 0.0037) {
        rig->run_until(t);
        const double now = static_cast<double>(rig->time.now_ps()) * 1e-12;
        worst = fmax(worst, fabs(rig->tracker.rpm_now() - ramp_rpm(rpm0, rate, now)));
    }
    // Quantisation +-0.125 1/min, averaged by the tracker; the ramp itself is extrapolated.
    EXPECT_LT(worst, 0.3);
    EXPECT_EQ(rig->tracker.gear(), 3);
    avc_speed_status_t st{};
    rig->tracker.status(&st);
    EXPECT_EQ(st.foreign_frames, 10u);  // k = 50, 150, ... 950
    EXPECT_EQ(st.bad_length_frames, 10u);
    EXPECT_EQ(st.jumps, 0u);
    EXPECT_NEAR(st.rate_rpm_s, rate, 2.0);
}

TEST(SpeedTracker, AnImplausibleCanValueIsRefusedAndThreeInARowLoseTheSource) {
    auto rig = std::make_unique<SpeedRig>();
    rig->start(AVC_SPEED_CAN);
    double t = 0.0;
    auto frame = [&](double rpm) {
        t += 0.01;
        ASSERT_TRUE(rig->can.schedule(static_cast<uint64_t>(t * 1e12), speed_frame(rig->cfg.can_speed, rpm)));
        rig->run_until(t + 0.0001);
    };
    for (int k = 0; k < 50; ++k) frame(3000.0);
    frame(6000.0);  // 3000 1/min in 10 ms: 300000 1/min per s, far beyond 5000
    for (int k = 0; k < 5; ++k) frame(3000.0);
    avc_speed_status_t st{};
    rig->tracker.status(&st);
    EXPECT_EQ(st.jumps, 1u);
    EXPECT_TRUE(rig->tracker.valid());
    EXPECT_NEAR(rig->tracker.rpm_now(), 3000.0f, 0.01f);
    for (int k = 0; k < 3; ++k) frame(100.0);
    EXPECT_FALSE(rig->tracker.valid());
    EXPECT_TRUE(rig->tracker.take_lost());
    // The new value, repeated, is taken as the truth again.
    for (int k = 0; k < 3; ++k) frame(100.0);
    EXPECT_TRUE(rig->tracker.valid());
    EXPECT_NEAR(rig->tracker.rpm_now(), 100.0f, 0.01f);
}

TEST(SpeedTracker, ABoardAtAnotherBitrateHearsNothingAndSaysSo) {
    auto rig = std::make_unique<SpeedRig>();
    rig->can.set_bus_bitrate(250000);
    rig->start(AVC_SPEED_CAN);  // 500 kbit/s
    for (int k = 1; k < 50; ++k) {
        ASSERT_TRUE(rig->can.schedule(static_cast<uint64_t>(k * 0.01 * 1e12), speed_frame(rig->cfg.can_speed, 2000.0)));
    }
    rig->run_until(0.6);
    avc_speed_status_t st{};
    rig->tracker.status(&st);
    EXPECT_FALSE(rig->tracker.valid());
    EXPECT_EQ(st.events, 0u);
    EXPECT_EQ(st.bus_errors, 49u);
}

TEST(SpeedConfig, EverySettingHasItsRange) {
    avc::DeviceError e;
    EXPECT_TRUE(avc::validate_speed_config(avc::default_board_config().speed, &e));
    struct Case {
        const char* field;
        void (*edit)(avc_speed_config_t&);
    };
    const Case cases[] = {
        {"source", [](avc_speed_config_t& s) { s.source = 3; }},
        {"timeout_s", [](avc_speed_config_t& s) { s.timeout_s = 0.0f; }},
        {"timeout_s", [](avc_speed_config_t& s) { s.timeout_s = NAN; }},
        {"max_rate_rpm_s", [](avc_speed_config_t& s) { s.max_rate_rpm_s = 1e9f; }},
        {"tracking_s", [](avc_speed_config_t& s) { s.tracking_s = 0.0f; }},
        {"tach_pulses_per_rev", [](avc_speed_config_t& s) { s.tach_pulses_per_rev = 0.0f; }},
        {"tach_glitch_fraction", [](avc_speed_config_t& s) { s.tach_glitch_fraction = 1.0f; }},
        {"can_bitrate", [](avc_speed_config_t& s) { s.can_bitrate = 100000; }},
        {"can_latency_s", [](avc_speed_config_t& s) { s.can_latency_s = -0.001f; }},
        {"start_bit", [](avc_speed_config_t& s) { s.can_speed.start_bit = 60; }},
        {"can_speed", [](avc_speed_config_t& s) {
             s.source = AVC_SPEED_CAN;
             s.can_speed.enabled = 0;
         }},
    };
    for (const Case& c : cases) {
        avc_speed_config_t s = avc::default_board_config().speed;
        c.edit(s);
        EXPECT_FALSE(avc::validate_speed_config(s, &e)) << c.field;
        EXPECT_STREQ(e.field, c.field);
    }
}

// The board's drivers on plain memory standing for the registers: what their interrupts
// take from a mailbox or a capture register.
TEST(BoardSpeedDrivers, AFullMailboxBecomesAFrameWithItsBytesInOrder) {
    // Standard id 0x181 at ID[28:18], 8 bytes: WORD0 holds bytes 0..3 big-endian.
    const uint32_t cs = avc::board::mb_cs_code(avc::board::kMbCodeRxFull) | (8u << 16);
    const avc::hal::CanFrame f =
        avc::board::frame_of_mailbox(cs, 0x181u << 18, 0x2EE10300u, 0x07000000u, 1234u);
    EXPECT_EQ(f.id, 0x181u);
    EXPECT_EQ(f.extended, 0);
    EXPECT_EQ(f.dlc, 8);
    EXPECT_EQ(f.ticks, 1234u);
    const uint8_t want[8] = {0x2E, 0xE1, 0x03, 0x00, 0x07, 0x00, 0x00, 0x00};
    for (int i = 0; i < 8; ++i) EXPECT_EQ(f.data[i], want[i]) << i;
    // Extended: the 29 bits as they are.
    const avc::hal::CanFrame x =
        avc::board::frame_of_mailbox(cs | avc::board::kMbCsIde, 0x18FEF100u, 0, 0, 0);
    EXPECT_EQ(x.extended, 1);
    EXPECT_EQ(x.id, 0x18FEF100u);
    // The bench's speed in it decodes through the board's own signal code: Motorola 16 bits
    // from bit 7 at 0.25 1/min, 0x2EE1 = 12001 -> 3000.25 1/min.
    avc_can_signal_t speed = signal(AVC_CAN_MOTOROLA, 7, 16, false, 0.25f);
    float v = 0.0f;
    ASSERT_TRUE(avc::can_signal_value(speed, f.data, f.dlc, &v));
    EXPECT_FLOAT_EQ(v, 3000.25f);
}

TEST(BoardSpeedDrivers, TheCanInterruptEmptiesEveryFullMailboxIntoTheRing) {
    alignas(8) static avc::board::FlexCanRegisters regs{};
    avc::native::VirtualTime time;
    avc::native::VirtualTimebase timebase(time);
    avc::native::ManualClock clock(time);
    avc::board::FlexCanBus bus;
    bus.attach(&regs, &timebase, &clock);
    // Two full mailboxes (a standard and an extended frame) and one still empty.
    regs.MB[1].CS = avc::board::mb_cs_code(avc::board::kMbCodeRxFull) | (4u << 16);
    regs.MB[1].ID = 0x100u << 18;
    regs.MB[1].WORD0 = 0x01020304u;
    regs.MB[5].CS = avc::board::mb_cs_code(avc::board::kMbCodeRxOverrun) | avc::board::kMbCsIde | (2u << 16);
    regs.MB[5].ID = 0x1ABCDEFu;
    regs.MB[5].WORD0 = 0xAABB0000u;
    regs.MB[2].CS = avc::board::mb_cs_code(avc::board::kMbCodeRxEmpty);
    regs.IFLAG1 = (1u << 1) | (1u << 5);
    time.advance_ps(1000000000ull);  // 1 ms: 24000 ticks
    bus.on_interrupt();
    avc::hal::CanFrame f{};
    ASSERT_TRUE(bus.pop(&f));
    EXPECT_EQ(f.id, 0x100u);
    EXPECT_EQ(f.dlc, 4);
    EXPECT_EQ(f.data[0], 1);
    EXPECT_EQ(f.data[3], 4);
    EXPECT_EQ(f.ticks, 24000u);
    ASSERT_TRUE(bus.pop(&f));
    EXPECT_EQ(f.id, 0x1ABCDEFu);
    EXPECT_EQ(f.extended, 1);
    EXPECT_EQ(f.data[1], 0xBB);
    EXPECT_FALSE(bus.pop(&f));
    EXPECT_EQ(bus.dropped(), 1u);  // the overrun: the controller lost the one before
    // Both re-armed to receive again, the extended one as extended.
    EXPECT_EQ(avc::board::mb_code(regs.MB[1].CS), avc::board::kMbCodeRxEmpty);
    EXPECT_EQ(avc::board::mb_code(regs.MB[5].CS), avc::board::kMbCodeRxEmpty);
    EXPECT_TRUE(regs.MB[5].CS & avc::board::kMbCsIde);
}

TEST(BoardSpeedDrivers, ACapturedEdgeKeepsTheHardwaresStamp) {
    alignas(8) static avc::board::GptRegisters regs{};
    avc::board::GptEdgeCapture capture;
    capture.attach(&regs);
    ASSERT_TRUE(capture.start());
    EXPECT_EQ(regs.CR & avc::board::gpt_cr_im1(3), avc::board::gpt_cr_im1(avc::board::kGptCaptureRising));
    EXPECT_TRUE(regs.IR & avc::board::kGptIrIf1ie);
    regs.ICR1 = 0xFFFFFFF0u;  // just before the counter wraps
    regs.SR = avc::board::kGptSrIf1;
    capture.on_interrupt();
    regs.SR = 0;  // no new edge: nothing more
    capture.on_interrupt();
    uint32_t t = 0;
    ASSERT_TRUE(capture.pop(&t));
    EXPECT_EQ(t, 0xFFFFFFF0u);
    EXPECT_FALSE(capture.pop(&t));
    EXPECT_EQ(avc::board::flexcan_ctrl1(500000), 0x03624002u);  // PRESDIV 3, 12 quanta, RJW 2
    EXPECT_EQ(avc::board::flexcan_ctrl1(33333), 0u);
}

}  // namespace
