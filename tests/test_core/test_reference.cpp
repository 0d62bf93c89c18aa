// Reference generation and table interpolation against exact trigonometry.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "avc/oscillator.hpp"
#include "avc/transfer_table.hpp"

namespace {

constexpr double kTwoPi = 6.283185307179586476925;

double amplitude_error(float c, float s) { return std::fabs(std::hypot(c, s) - 1.0); }

double phase_error_deg(float c, float s, double exact_radians) {
    const double got = std::atan2(s, c);
    double d = got - exact_radians;
    d -= kTwoPi * std::floor((d + kTwoPi / 2) / kTwoPi);
    return std::fabs(d) * 360.0 / kTwoPi;
}

// Phases spread over the whole cycle, off the table's grid: f(phase, radians) for each.
template <typename F>
void over_all_phases(F f) {
    for (uint64_t i = 0; i < 200003; ++i) {
        const uint64_t phase = i * 92233720368547ull * 1000ull + 12345ull;
        f(phase, static_cast<double>(phase) / 18446744073709551616.0 * kTwoPi);
    }
}

TEST(Reference, TableAccuracyOverAllPhases) {
    double worst_amplitude = 0.0;
    double worst_phase = 0.0;
    double worst_value = 0.0;
    over_all_phases([&](uint64_t phase, double radians) {
        float c = 0, s = 0;
        avc::cos_sin(phase, c, s);
        worst_amplitude = std::max(worst_amplitude, amplitude_error(c, s));
        worst_phase = std::max(worst_phase, phase_error_deg(c, s, radians));
        worst_value = std::max(worst_value, std::fabs(c - std::cos(radians)));
        worst_value = std::max(worst_value, std::fabs(s - std::sin(radians)));
    });
    EXPECT_LT(worst_amplitude, 1e-4);
    EXPECT_LT(worst_phase, 0.05);
    // Linear interpolation bound (2 pi / 512)^2 / 8 plus float rounding.
    EXPECT_LT(worst_value, 1.9e-5 + 1e-6);
}

// The grid point and a short series: float precision everywhere (what the controller's
// per-sample rotation needs, applied up to 32 times in a row).
TEST(Reference, PreciseCosSinOverAllPhases) {
    double worst = 0.0;
    over_all_phases([&](uint64_t phase, double radians) {
        float c = 0, s = 0;
        avc::cos_sin_precise(phase, c, s);
        worst = std::max({worst, std::fabs(c - std::cos(radians)), std::fabs(s - std::sin(radians))});
    });
    EXPECT_LT(worst, 3e-7);
}

// The controller's phasors between two readings of the accumulator: 32 rotations by the
// per-sample step stay within the table's own accuracy of the exact phase.
TEST(Reference, ThirtyTwoRotationsStayOnTheExactPhase) {
    for (double f : {37.0, 1234.5, 4321.0, 8999.0}) {
        avc::PhaseAccumulator acc;
        acc.set_frequency(f, 20000.0);
        acc.advance(777);
        float rc = 0, rs = 0, c = 0, s = 0;
        avc::cos_sin_precise(acc.increment(), rc, rs);
        avc::cos_sin(acc.phase(), c, s);
        double worst = 0.0;
        for (int k = 1; k <= 32; ++k) {
            const float zc = c * rc - s * rs;
            const float zs = c * rs + s * rc;
            c = zc;
            s = zs;
            const double radians = static_cast<double>(acc.phase() + acc.increment() * static_cast<uint64_t>(k)) /
                                   18446744073709551616.0 * kTwoPi;
            worst = std::max({worst, std::fabs(c - std::cos(radians)), std::fabs(s - std::sin(radians))});
        }
        EXPECT_LT(worst, 1.9e-5 + 5e-6) << f;
    }
}

// f / fs = 2469 / 40000 exactly, so the exact phase after k samples is
// (k * 2469 mod 40000) / 40000 of a cycle, computable in integers.
double exact_cycles(uint64_t k) { return static_cast<double>((k * 2469ull) % 40000ull) / 40000.0; }

TEST(Reference, NoDriftOverOneBillionSamples) {
    avc::PhaseAccumulator acc;
    acc.set_frequency(1234.5, 20000.0);
    const uint64_t n = 1000000000ull;
    acc.advance(n);
    float c = 0, s = 0;
    avc::cos_sin(acc.phase(), c, s);
    EXPECT_LT(phase_error_deg(c, s, exact_cycles(n) * kTwoPi), 0.05);
    EXPECT_LT(amplitude_error(c, s), 1e-4);
}

TEST(Reference, SampleBySampleMatchesExactPhase) {
    avc::PhaseAccumulator acc;
    acc.set_frequency(1234.5, 20000.0);
    double worst = 0.0;
    const uint64_t n = 50000000ull;
    for (uint64_t k = 0; k < n; ++k) {
        if (k % 1000003ull == 0) {
            float c = 0, s = 0;
            avc::cos_sin(acc.phase(), c, s);
            worst = std::max(worst, phase_error_deg(c, s, exact_cycles(k) * kTwoPi));
        }
        acc.advance();
    }
    float c = 0, s = 0;
    avc::cos_sin(acc.phase(), c, s);
    worst = std::max(worst, phase_error_deg(c, s, exact_cycles(n) * kTwoPi));
    EXPECT_LT(worst, 0.05);
}

TEST(Reference, FrequencyChangeKeepsPhaseContinuous) {
    avc::PhaseAccumulator acc;
    acc.set_frequency(1000.0, 20000.0);
    acc.advance(777);
    const double before = static_cast<double>(acc.phase());
    acc.set_frequency(3000.0, 20000.0);
    EXPECT_EQ(static_cast<double>(acc.phase()), before);
    acc.advance();
    // One step at the new frequency: 3000/20000 of a cycle further.
    const double step = static_cast<double>(acc.phase() - static_cast<uint64_t>(before)) /
                        18446744073709551616.0;
    EXPECT_NEAR(step, 0.15, 1e-12);
}

TEST(TransferTable, DelayInterpolatesExactlyBetweenPoints) {
    // H = 0.5 e^{-j 2 pi f tau}: magnitude/phase interpolation is exact for a delay,
    // however coarse the grid (a re/im interpolation would shrink it mid-way).
    const double tau = 3.0 / 20000.0;
    std::vector<float> f, re, im;
    for (int i = 0; i <= 45; ++i) {
        const double hz = 500.0 + 100.0 * i;
        f.push_back(static_cast<float>(hz));
        re.push_back(static_cast<float>(0.5 * std::cos(-kTwoPi * hz * tau)));
        im.push_back(static_cast<float>(0.5 * std::sin(-kTwoPi * hz * tau)));
    }
    static avc::TransferTable<1, 1> table;
    const avc_table_t view{static_cast<int32_t>(f.size()), f.data(), re.data(), im.data()};
    table.load(view, 1, 1);
    for (double hz = 512.5; hz < 4990.0; hz += 37.0) {
        const avc::GridPosition at = table.locate(static_cast<float>(hz));
        ASSERT_TRUE(at.inside);
        const avc::Complex v = table.value(at, 0, 0);
        EXPECT_NEAR(std::hypot(v.re, v.im), 0.5, 1e-4);
        EXPECT_LT(phase_error_deg(v.re, v.im, -kTwoPi * hz * tau), 0.05);
    }
    EXPECT_FALSE(table.locate(499.0f).inside);
    EXPECT_FALSE(table.locate(5001.0f).inside);
}

}  // namespace
