// Reference generation: a 64-bit phase accumulator per harmonic and a cosine table.
//
// The accumulator holds the phase as a fraction of a cycle in units of 2^-64, so adding
// the increment is exact modulo one cycle: there is no accumulated rounding, whatever
// the run length, and a frequency change (a new increment) keeps the phase continuous.
// cos/sin come from a 512-entry table with linear interpolation: error <= (2 pi / 512)^2 / 8
// = 1.9e-5 in amplitude and about 1e-3 degree in phase (docs/CONTROL.md asks < 1e-4, < 0.05 deg).
#pragma once

#include <stdint.h>

namespace avc {

constexpr int kCosTableBits = 9;
constexpr int kCosTableSize = 1 << kCosTableBits;
constexpr double kPi = 3.14159265358979323846;

namespace detail {

// Taylor series for |x| <= pi; 30 terms reach double precision there.
constexpr double constexpr_cos(double x) {
    double term = 1.0;
    double sum = 1.0;
    const double x2 = x * x;
    for (int k = 1; k < 30; ++k) {
        term *= -x2 / static_cast<double>((2 * k - 1) * (2 * k));
        sum += term;
    }
    return sum;
}

constexpr double table_angle(int i) {
    // Reduce to [-pi, pi] so that the series stays accurate.
    const int j = (i > kCosTableSize / 2) ? i - kCosTableSize : i;
    return 2.0 * kPi * static_cast<double>(j) / static_cast<double>(kCosTableSize);
}

struct CosTable {
    float value[kCosTableSize];
    float slope[kCosTableSize];  // value[i + 1] - value[i], wrapped
};

constexpr CosTable make_cos_table() {
    CosTable t{};
    for (int i = 0; i < kCosTableSize; ++i) {
        const double here = constexpr_cos(table_angle(i));
        const double next = constexpr_cos(table_angle((i + 1) % kCosTableSize));
        t.value[i] = static_cast<float>(here);
        t.slope[i] = static_cast<float>(next - here);
    }
    return t;
}

inline constexpr CosTable kCosTable = make_cos_table();

}  // namespace detail

// cos and sin of a phase given in units of 2^-64 cycle.
inline void cos_sin(uint64_t phase, float& c, float& s) {
    const uint32_t index = static_cast<uint32_t>(phase >> (64 - kCosTableBits));
    // The next 32 bits below the index are the interpolation fraction.
    const uint32_t frac_bits = static_cast<uint32_t>(phase >> (32 - kCosTableBits));
    const float frac = static_cast<float>(frac_bits) * (1.0f / 4294967296.0f);
    // sin(theta) = cos(theta - pi/2): the same fraction, a quarter table earlier.
    const uint32_t sin_index = (index + (3u * kCosTableSize / 4u)) & (kCosTableSize - 1u);
    c = detail::kCosTable.value[index] + frac * detail::kCosTable.slope[index];
    s = detail::kCosTable.value[sin_index] + frac * detail::kCosTable.slope[sin_index];
}

// cos and sin to float precision: the table's grid point and a short series for the rest
// (|d| <= 2 pi / 512, the neglected d^6 / 720 below 5e-15). For a rotation applied many
// times in a row (the phasors of block adaptation), where the table's 1.9e-5 would add up.
inline void cos_sin_precise(uint64_t phase, float& c, float& s) {
    const uint32_t index = static_cast<uint32_t>(phase >> (64 - kCosTableBits));
    const uint32_t frac_bits = static_cast<uint32_t>(phase >> (32 - kCosTableBits));
    const float d = static_cast<float>(frac_bits) * static_cast<float>(2.0 * kPi / kCosTableSize / 4294967296.0);
    const uint32_t sin_index = (index + (3u * kCosTableSize / 4u)) & (kCosTableSize - 1u);
    const float c0 = detail::kCosTable.value[index];
    const float s0 = detail::kCosTable.value[sin_index];
    const float d2 = d * d;
    const float cd = 1.0f - d2 * (0.5f - d2 * (1.0f / 24.0f));
    const float sd = d * (1.0f - d2 * ((1.0f / 6.0f) - d2 * (1.0f / 120.0f)));
    c = c0 * cd - s0 * sd;
    s = s0 * cd + c0 * sd;
}

// Phase in 2^-64 cycle units for an angle in radians (any magnitude).
inline uint64_t phase_from_radians(double radians) {
    double cycles = radians / (2.0 * kPi);
    cycles -= static_cast<double>(static_cast<int64_t>(cycles));
    if (cycles < 0.0) cycles += 1.0;
    // 2^64 * cycles, split so the conversion never overflows (cycles < 1).
    const double scaled = cycles * 18446744073709551616.0;
    if (scaled >= 18446744073709551615.0) return 0;
    return static_cast<uint64_t>(scaled);
}

class PhaseAccumulator {
public:
    void reset() { phase_ = 0; }
    // f/fs is formed in double: a float ratio would drift by whole cycles over 1e9 samples.
    void set_frequency(double f_hz, double fs_hz) {
        const double ratio = f_hz / fs_hz;
        increment_ = (ratio > 0.0 && ratio < 1.0)
                         ? static_cast<uint64_t>(ratio * 18446744073709551616.0 + 0.5)
                         : 0;
    }
    void advance() { phase_ += increment_; }
    // n steps at once; exact because the accumulator arithmetic is modulo 2^64.
    void advance(uint64_t n) { phase_ += increment_ * n; }
    uint64_t phase() const { return phase_; }
    uint64_t increment() const { return increment_; }

private:
    uint64_t phase_ = 0;
    uint64_t increment_ = 0;
};

}  // namespace avc
