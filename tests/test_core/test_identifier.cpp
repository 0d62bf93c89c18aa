// On-board stepped-sine identification against plants whose response is known in closed
// form: a gain with a pure delay, and a first-order recursion.
#include <gtest/gtest.h>
#include <math.h>

#include <complex>
#include <deque>

#include "avc/app/identifier.hpp"

namespace {

constexpr float kFs = 20000.0f;
constexpr float kAmpGain = 45.0f;
constexpr float kDacVref = 3.3f;
constexpr float kVdc = 60.0f;

avc_msg_ident_t request(uint16_t points, float f0, float f1) {
    avc_msg_ident_t r{};
    r.actuator = 0;
    r.n_actuators = 1;
    r.log_spacing = 1;
    r.n_points = points;
    r.f_start_hz = f0;
    r.f_stop_hz = f1;
    r.amplitude_v = 20.0f;
    r.settle_s = 0.01f;
    r.measure_s = 0.05f;
    r.v_dc = kVdc;
    r.amp_gain = kAmpGain;
    r.dac_vref = kDacVref;
    return r;
}

// Amplifier volts around V_DC from the DAC code the identifier wrote (quantised, as the
// real chain is).
float drive_volts(uint16_t code) { return static_cast<float>(code) / 4096.0f * kDacVref * kAmpGain - kVdc; }

template <typename Plant>
void run(avc::Identifier& id, Plant&& plant) {
    float e[AVC_MAX_SENSORS] = {};
    uint16_t codes[2] = {0, 0};
    for (int guard = 0; guard < 20000000 && id.state() == AVC_IDENT_RUNNING; ++guard) {
        ASSERT_TRUE(id.step(e, codes));
        e[0] = plant(drive_volts(codes[0]));  // what the sensor reads at the next sample
    }
}

TEST(Identifier, GainWithDelayGivesItsExactResponse) {
    static avc::PathTable table;
    avc::Identifier id;
    avc::DeviceError field;
    ASSERT_EQ(id.start(request(12, 200.0f, 5000.0f), 1, kFs, table, &field), AVC_LINK_OK);
    const float gain = 0.013f;
    const int delay = 3;  // samples of transport delay, plus the one of the loop
    std::deque<float> line(delay, 0.0f);
    run(id, [&](float u) {
        line.push_back(u);
        const float y = gain * line.front();
        line.pop_front();
        return y;
    });
    ASSERT_EQ(id.state(), AVC_IDENT_DONE);
    ASSERT_EQ(table.n_points, 12);
    for (int k = 0; k < 12; ++k) {
        const double w = 2.0 * M_PI * table.freqs_hz[k] / kFs;
        const std::complex<double> expect = static_cast<double>(gain) * std::exp(std::complex<double>(0, -w * (delay + 1)));
        const std::complex<double> got(table.re[k], table.im[k]);
        EXPECT_LT(std::abs(got - expect) / std::abs(expect), 2e-3) << table.freqs_hz[k] << " Hz";
    }
}

TEST(Identifier, FirstOrderRecursionMatchesItsTransferFunction) {
    static avc::PathTable table;
    avc::Identifier id;
    avc::DeviceError field;
    ASSERT_EQ(id.start(request(20, 100.0f, 8000.0f), 1, kFs, table, &field), AVC_LINK_OK);
    const double a = 0.9, b = 0.02;
    double y = 0.0;
    run(id, [&](float u) {
        y = a * y + b * u;  // y[n+1] = a y[n] + b u[n]
        return static_cast<float>(y);
    });
    ASSERT_EQ(id.state(), AVC_IDENT_DONE);
    for (int k = 0; k < 20; ++k) {
        // e[n] = y[n] with y[n] = a y[n-1] + b u[n-1]:  H(z) = b z^-1 / (1 - a z^-1)
        const std::complex<double> z = std::exp(std::complex<double>(0, 2.0 * M_PI * table.freqs_hz[k] / kFs));
        const std::complex<double> expect = b / z / (1.0 - a / z);
        const std::complex<double> got(table.re[k], table.im[k]);
        EXPECT_LT(std::abs(got - expect) / std::abs(expect), 3e-3) << table.freqs_hz[k] << " Hz";
    }
}

TEST(Identifier, RejectsRequestsItCannotRunAndNamesTheField) {
    static avc::PathTable table;
    avc::Identifier id;
    avc::DeviceError field;
    avc_msg_ident_t r = request(10, 100.0f, 9500.0f);  // above 0.45 fs
    EXPECT_EQ(id.start(r, 1, kFs, table, &field), AVC_LINK_ERR_RANGE);
    EXPECT_STREQ(field.field, "f_stop_hz");
    EXPECT_TRUE(field.has_range);
    EXPECT_FLOAT_EQ(field.hi, 0.45f * kFs);
    r = request(10, 1e-30f, 5000.0f);  // found by the fuzzer: one period would last forever
    EXPECT_EQ(id.start(r, 1, kFs, table, &field), AVC_LINK_ERR_RANGE);
    EXPECT_STREQ(field.field, "f_start_hz");
    r = request(10, 100.0f, 5000.0f);
    r.amplitude_v = 70.0f;  // V_DC - 70 V is below the amplifier's 0 V
    EXPECT_EQ(id.start(r, 1, kFs, table, &field), AVC_LINK_ERR_RANGE);
    EXPECT_STREQ(field.field, "amplitude_v");
    EXPECT_FLOAT_EQ(field.hi, 60.0f);  // V_DC 60 V: 60 V of room below it
    r = request(10, 100.0f, 5000.0f);
    r.actuator = 1;  // only one actuator
    EXPECT_EQ(id.start(r, 1, kFs, table, &field), AVC_LINK_ERR_RANGE);
    EXPECT_STREQ(field.field, "actuator");
    // Flags that are not flags: refused, not taken as "true".
    r = request(10, 100.0f, 5000.0f);
    r.log_spacing = 7;
    EXPECT_EQ(id.start(r, 1, kFs, table, &field), AVC_LINK_ERR_RANGE);
    EXPECT_STREQ(field.field, "log_spacing");
    r = request(10, 100.0f, 5000.0f);
    r.apply = 9;
    EXPECT_EQ(id.start(r, 1, kFs, table, &field), AVC_LINK_ERR_RANGE);
    EXPECT_STREQ(field.field, "apply");
    r = request(10, 100.0f, 5000.0f);
    r.amp_gain = 3e38f;
    EXPECT_EQ(id.start(r, 1, kFs, table, &field), AVC_LINK_ERR_RANGE);
    EXPECT_STREQ(field.field, "amp_gain");
    EXPECT_EQ(id.state(), AVC_IDENT_IDLE);
}

TEST(Identifier, AbortReturnsTheOutputToVdc) {
    static avc::PathTable table;
    avc::Identifier id;
    avc::DeviceError field;
    ASSERT_EQ(id.start(request(10, 100.0f, 5000.0f), 1, kFs, table, &field), AVC_LINK_OK);
    float e[AVC_MAX_SENSORS] = {};
    uint16_t codes[2];
    for (int i = 0; i < 100; ++i) id.step(e, codes);
    id.abort();
    ASSERT_TRUE(id.step(e, codes));
    EXPECT_NEAR(drive_volts(codes[0]), 0.0f, kDacVref * kAmpGain / 4096.0f);
    EXPECT_EQ(id.state(), AVC_IDENT_ABORTED);
    EXPECT_FALSE(id.step(e, codes));
}

}  // namespace
