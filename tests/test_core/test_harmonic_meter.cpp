// The status's per-harmonic levels: tones of known amplitude and phase at known
// frequencies, with noise and a DC rest, read back at every sensor; a gap in the samples
// keeps the lock; a change of frequency is followed; the level before control is kept.
#include <gtest/gtest.h>
#include <math.h>

#include <random>

#include "avc/app/harmonic_meter.hpp"

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr float kFs = 20000.0f;

struct Tone {
    double f_hz, amplitude_v, phase;
};

// Sample k of sensor s: two tones per sensor (amplitudes differ by sensor), white noise.
float signal(const Tone* tones, int n_tones, int s, uint64_t k, float noise) {
    double v = 0.0;
    for (int t = 0; t < n_tones; ++t) {
        v += tones[t].amplitude_v * (1.0 + s) * cos(2.0 * kPi * tones[t].f_hz * static_cast<double>(k) / kFs +
                                                   tones[t].phase + s);
    }
    return static_cast<float>(v) + noise;
}

TEST(HarmonicMeter, ReadsTheAmplitudeOfEachHarmonicAtEachSensor) {
    avc::HarmonicMeter meter;
    meter.init(kFs, 0.1f, 3);
    const Tone tones[2] = {{1150.0, 0.010, 0.3}, {2300.0, 0.002, 1.1}};
    const float freqs[2] = {1150.0f, 2300.0f};
    meter.set_frequencies(freqs, 2);
    std::mt19937 rng(4);
    std::normal_distribution<float> noise(0.0f, 0.005f);
    float e[3];
    for (uint64_t k = 0; k < 20000; ++k) {  // 1 s: ten time constants
        for (int s = 0; s < 3; ++s) e[s] = signal(tones, 2, s, k, noise(rng));
        meter.add(e);
    }
    for (int s = 0; s < 3; ++s) {
        // Noise 5 mV rms in a 1.6 Hz equivalent band (1 / (4 x 0.1 s)) adds about 0.1 mV.
        EXPECT_NEAR(meter.level_v(0, s), 0.010 * (1 + s), 3e-4) << s;
        EXPECT_NEAR(meter.level_v(1, s), 0.002 * (1 + s), 3e-4) << s;
    }
    EXPECT_EQ(meter.level_v(2, 0), 0.0f);  // not a harmonic
    EXPECT_EQ(meter.level_v(0, 3), 0.0f);  // not a sensor
}

TEST(HarmonicMeter, AGapInTheSamplesKeepsTheLockAndAFrequencyChangeIsFollowed) {
    avc::HarmonicMeter meter;
    meter.init(kFs, 0.05f, 1);
    const float f1[1] = {1000.0f};
    meter.set_frequencies(f1, 1);
    const Tone tone[1] = {{1000.0, 0.5, 0.0}};
    float e[1];
    uint64_t k = 0;
    for (; k < 10000; ++k) {
        e[0] = signal(tone, 1, 0, k, 0.0f);
        meter.add(e);
    }
    // 12345 samples never arrive (a ring overflow): the meter moves its phase on.
    meter.skip(12345);
    k += 12345;
    for (uint64_t end = k + 200; k < end; ++k) {  // 10 ms: far shorter than the average
        e[0] = signal(tone, 1, 0, k, 0.0f);
        meter.add(e);
    }
    EXPECT_NEAR(meter.level_v(0, 0), 0.5, 0.005);
    meter.capture_before();
    // The tone moves to 1200 Hz and halves; the meter is told the new frequency.
    const float f2[1] = {1200.0f};
    meter.set_frequencies(f2, 1);
    const Tone moved[1] = {{1200.0, 0.25, 0.7}};
    for (uint64_t end = k + 20000; k < end; ++k) {
        e[0] = signal(moved, 1, 0, k, 0.0f);
        meter.add(e);
    }
    EXPECT_NEAR(meter.level_v(0, 0), 0.25, 0.0025);
    EXPECT_NEAR(meter.level_before_v(0, 0), 0.5, 0.005);
}

TEST(HarmonicMeter, TheOscillatorKeepsItsMagnitudeOverTenMinutesOfSingleSteps) {
    avc::HarmonicMeter meter;
    meter.init(kFs, 0.1f, 1);
    const float f[1] = {4321.0f};
    meter.set_frequencies(f, 1);
    // Ten minutes of silence sample by sample, then one second of a 1 V tone: it reads
    // 1 V only if the recursive oscillator kept |z| = 1 all along (its phase may wander;
    // without renormalisation float rounding drifts the magnitude by about 1e-7 a step).
    float e[1] = {0.0f};
    for (int i = 0; i < 20000 * 600; ++i) meter.add(e);
    const Tone tone[1] = {{4321.0, 1.0, 0.4}};
    for (uint64_t k = 0; k < 20000; ++k) {
        e[0] = signal(tone, 1, 0, k, 0.0f);
        meter.add(e);
    }
    EXPECT_NEAR(meter.level_v(0, 0), 1.0, 0.002);
}

}  // namespace
