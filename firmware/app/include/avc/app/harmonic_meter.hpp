// Tone level of every controlled harmonic at every sensor, for the status: a lock-in at
// each tracked frequency (a recursive oscillator, renormalised) with a one-pole average
// of the in-phase and quadrature parts. Amplitude = 2 |mean(e exp(-j theta))|, the peak
// of a tone in volts at the ADC pin. It runs in the main loop on the samples the ring
// hands over, never in the interrupt, and keeps the levels it had when control last
// started ("before"), so the monitor can show what control achieved at each point.
// Fixed-size state, no heap; time is the sample count it is given.
#pragma once

#include <stdint.h>

#include "avc/config.h"

namespace avc {

class HarmonicMeter {
public:
    // average_s: time constant of the level average (0.1 s resolves 10 Hz between tones).
    void init(float fs_hz, float average_s, int n_sensors);
    // The harmonics' frequencies now (Hz; 0 or above 0.5 fs: not measured). Cheap when
    // nothing changed; a change keeps the oscillator's phase.
    void set_frequencies(const float* frequencies_hz, int n_harmonics);
    // One sample: sensor errors in volts (bias removed), n_sensors of them.
    void add(const float* error_v);
    // Samples that never arrived (a ring overflow): the oscillators move on.
    void skip(uint32_t samples);
    // Keep the levels now as the levels before control.
    void capture_before();
    // Peak tone amplitude, V, of harmonic n at sensor s (0 outside what is measured).
    float level_v(int n, int s) const;
    float level_before_v(int n, int s) const;
    int n_harmonics() const { return n_harmonics_; }

private:
    void advance(int n, uint32_t samples);

    float fs_hz_ = 0.0f;
    float alpha_ = 0.0f;
    int n_sensors_ = 0;
    int n_harmonics_ = 0;
    uint32_t since_renormalise_ = 0;
    float frequency_hz_[AVC_MAX_HARMONICS] = {};
    float cos_[AVC_MAX_HARMONICS] = {};  // oscillator state: cos theta, sin theta
    float sin_[AVC_MAX_HARMONICS] = {};
    float step_cos_[AVC_MAX_HARMONICS] = {};  // rotation per sample
    float step_sin_[AVC_MAX_HARMONICS] = {};
    float in_phase_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};
    float quadrature_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};
    float before_v_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};
};

}  // namespace avc
