#include "avc/app/harmonic_meter.hpp"

#include <math.h>

namespace avc {

namespace {
constexpr float kTwoPi = 6.28318530717958647692f;
constexpr uint32_t kRenormaliseEvery = 256;  // float rotation drifts about 1e-7 per step
}  // namespace

void HarmonicMeter::init(float fs_hz, float average_s, int n_sensors) {
    *this = HarmonicMeter{};
    fs_hz_ = fs_hz;
    alpha_ = 1.0f / (average_s * fs_hz);
    n_sensors_ = n_sensors < 0 ? 0 : (n_sensors > AVC_MAX_SENSORS ? AVC_MAX_SENSORS : n_sensors);
    for (int n = 0; n < AVC_MAX_HARMONICS; ++n) cos_[n] = 1.0f;
}

void HarmonicMeter::set_frequencies(const float* frequencies_hz, int n_harmonics) {
    if (n_harmonics < 0) n_harmonics = 0;
    if (n_harmonics > AVC_MAX_HARMONICS) n_harmonics = AVC_MAX_HARMONICS;
    for (int n = n_harmonics; n < n_harmonics_; ++n) {
        for (int s = 0; s < AVC_MAX_SENSORS; ++s) in_phase_[n][s] = quadrature_[n][s] = before_v_[n][s] = 0.0f;
        frequency_hz_[n] = 0.0f;
    }
    n_harmonics_ = n_harmonics;
    for (int n = 0; n < n_harmonics; ++n) {
        float f = frequencies_hz[n];
        if (!(f > 0.0f && f < 0.5f * fs_hz_)) f = 0.0f;
        if (f == frequency_hz_[n]) continue;
        frequency_hz_[n] = f;
        const float step = kTwoPi * f / fs_hz_;
        step_cos_[n] = cosf(step);
        step_sin_[n] = sinf(step);
    }
}

void HarmonicMeter::add(const float* error_v) {
    for (int n = 0; n < n_harmonics_; ++n) {
        if (frequency_hz_[n] == 0.0f) continue;
        const float c = cos_[n];
        const float s = sin_[n];
        for (int k = 0; k < n_sensors_; ++k) {
            in_phase_[n][k] += alpha_ * (error_v[k] * c - in_phase_[n][k]);
            quadrature_[n][k] += alpha_ * (error_v[k] * s - quadrature_[n][k]);
        }
    }
    skip(1);
}

void HarmonicMeter::skip(uint32_t samples) {
    for (int n = 0; n < n_harmonics_; ++n) {
        if (frequency_hz_[n] != 0.0f) advance(n, samples);
    }
    if (samples == 1 && ++since_renormalise_ < kRenormaliseEvery) return;
    since_renormalise_ = 0;
    for (int n = 0; n < n_harmonics_; ++n) {
        const float g = 1.5f - 0.5f * (cos_[n] * cos_[n] + sin_[n] * sin_[n]);  // Newton step to |z| = 1
        cos_[n] *= g;
        sin_[n] *= g;
    }
}

void HarmonicMeter::advance(int n, uint32_t samples) {
    if (samples == 1) {
        const float c = cos_[n] * step_cos_[n] - sin_[n] * step_sin_[n];
        sin_[n] = sin_[n] * step_cos_[n] + cos_[n] * step_sin_[n];
        cos_[n] = c;
        return;
    }
    // A gap: the phase moves on in closed form (double: the product grows with the gap).
    const double turns = static_cast<double>(samples) * static_cast<double>(frequency_hz_[n]) /
                         static_cast<double>(fs_hz_);
    const double theta = atan2(static_cast<double>(sin_[n]), static_cast<double>(cos_[n])) +
                         2.0 * 3.14159265358979323846 * (turns - floor(turns));
    cos_[n] = static_cast<float>(cos(theta));
    sin_[n] = static_cast<float>(sin(theta));
}

void HarmonicMeter::capture_before() {
    for (int n = 0; n < n_harmonics_; ++n) {
        for (int s = 0; s < n_sensors_; ++s) before_v_[n][s] = level_v(n, s);
    }
}

float HarmonicMeter::level_v(int n, int s) const {
    if (n < 0 || n >= n_harmonics_ || s < 0 || s >= n_sensors_ || frequency_hz_[n] == 0.0f) return 0.0f;
    return 2.0f * sqrtf(in_phase_[n][s] * in_phase_[n][s] + quadrature_[n][s] * quadrature_[n][s]);
}

float HarmonicMeter::level_before_v(int n, int s) const {
    if (n < 0 || n >= n_harmonics_ || s < 0 || s >= n_sensors_) return 0.0f;
    return before_v_[n][s];
}

}  // namespace avc
