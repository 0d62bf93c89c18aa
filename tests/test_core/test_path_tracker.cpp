// The path tracker on its own: a static plant of known paths, two actuators whose
// coefficients stand 100 times the dither away from zero (the double-precision step's
// case), a table 150 degrees off as the prior; the estimate must find the plant's paths.
#include <gtest/gtest.h>
#include <math.h>

#include <complex>
#include <random>

#include "avc/oscillator.hpp"
#include "avc/path_tracker.hpp"

namespace {

using Cx = std::complex<double>;
constexpr double kPi = 3.14159265358979323846;
constexpr float kFs = 20000.0f;
constexpr int kSensors = 3;
constexpr int kActuators = 2;

TEST(PathTracker, FindsThePathsFromTheDitherAloneWithCoefficientsFarFromZero) {
    const Cx h[kSensors][kActuators] = {{{0.05, 0.02}, {-0.01, 0.03}},
                                        {{0.02, -0.04}, {0.06, 0.01}},
                                        {{-0.03, -0.01}, {0.02, -0.05}}};
    const Cx d[kSensors] = {{0.2, 0.1}, {-0.15, 0.05}, {0.05, -0.2}};
    avc::PathTracker tracker;
    const avc::PathTrackerSettings settings{0.05f, 400, 200.0f, 20};  // a plant that stands still: a long memory
    tracker.configure(kSensors, kActuators, 1, 0x7u, settings);
    // The controller's current values: the true paths turned by 150 degrees.
    float hc[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS] = {};
    float hs[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS] = {};
    const Cx turn = std::polar(1.0, 150.0 * kPi / 180.0);
    for (int s = 0; s < kSensors; ++s) {
        for (int a = 0; a < kActuators; ++a) {
            hc[s][a] = static_cast<float>((h[s][a] * turn).real());
            hs[s][a] = static_cast<float>((h[s][a] * turn).imag());
        }
    }
    // Coefficients (Uc, Us) of 5 V, a hundred times the dither.
    float wc[AVC_MAX_ACTUATORS][AVC_MAX_HARMONICS] = {};
    float ws[AVC_MAX_ACTUATORS][AVC_MAX_HARMONICS] = {};
    wc[0][0] = 3.0f;
    ws[0][0] = -4.0f;
    wc[1][0] = -5.0f;
    ws[1][0] = 0.5f;
    std::mt19937 rng(7);
    std::normal_distribution<float> noise(0.0f, 1e-4f);
    avc::PhaseAccumulator phase;
    phase.set_frequency(2500.0, kFs);
    int blocks = 0;
    for (uint64_t k = 0; blocks < 120; ++k) {
        float c, sn;
        avc::cos_sin(phase.phase(), c, sn);
        const double theta = 2.0 * kPi * 2500.0 * static_cast<double>(k) / kFs;
        float x[AVC_MAX_SENSORS] = {};
        for (int s = 0; s < kSensors; ++s) {
            Cx e = d[s];
            for (int a = 0; a < kActuators; ++a) {
                // W = Uc - j Us of what is driven, dither included.
                const Cx w(wc[a][0] + tracker.dither_c(0, a), -(ws[a][0] + tracker.dither_s(0, a)));
                e += h[s][a] * w;
            }
            x[s] = static_cast<float>((e * std::polar(1.0, theta)).real()) + noise(rng);
        }
        if (tracker.accumulate(x, &c, &sn, wc, ws, 1u)) {
            ++blocks;
            for (int s = 0; s < kSensors; ++s) ASSERT_TRUE(tracker.update(0, s, hc, hs, 0.0f));
            ASSERT_TRUE(tracker.finish(0));
        }
        phase.advance();
    }
    for (int s = 0; s < kSensors; ++s) {
        for (int a = 0; a < kActuators; ++a) {
            const Cx estimate(hc[s][a], hs[s][a]);
            EXPECT_LT(std::abs(estimate - h[s][a]), 0.05 * std::abs(h[s][a])) << s << " " << a;
        }
    }
    // Nothing is left to update until the next block ends.
    EXPECT_FALSE(tracker.update(0, 0, hc, hs, 0.0f));
    EXPECT_FALSE(tracker.finish(0));
    EXPECT_EQ(tracker.blocks(), 120u);
}

TEST(PathTracker, DitherIsBoundedAndChangesFromBlockToBlock) {
    avc::PathTracker tracker;
    tracker.configure(1, 2, 2, 0x1u, avc::PathTrackerSettings{0.1f, 100, 10.0f, 20});
    float wc[AVC_MAX_ACTUATORS][AVC_MAX_HARMONICS] = {};
    float ws[AVC_MAX_ACTUATORS][AVC_MAX_HARMONICS] = {};
    float x[AVC_MAX_SENSORS] = {};
    const float c[2] = {1.0f, 1.0f};
    const float s[2] = {0.0f, 0.0f};
    int changes = 0;
    float last = tracker.dither_c(0, 0);
    for (int k = 0; k < 100 * 64; ++k) {
        for (int n = 0; n < 2; ++n) {
            for (int a = 0; a < 2; ++a) {
                const float amplitude = hypotf(tracker.dither_c(n, a), tracker.dither_s(n, a));
                ASSERT_NEAR(amplitude, 0.1f, 1e-6f);
            }
        }
        if (tracker.accumulate(x, c, s, wc, ws, 0x3u)) {
            changes += tracker.dither_c(0, 0) != last ? 1 : 0;
            last = tracker.dither_c(0, 0);
        }
    }
    // Random signs: about half of 64 blocks change the sign of one component.
    EXPECT_GT(changes, 16);
    EXPECT_LT(changes, 48);
}

}  // namespace
