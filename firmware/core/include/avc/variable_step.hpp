// Variable step size (docs/CONTROL.md section 5): each harmonic's step is scaled by how
// consistent its updates are. Far from the optimum the update points the same way sample
// after sample and the full step is kept; at the optimum it is noise, and the step falls
// to its floor, which lowers the coefficients' noise (the misadjustment) by the same share.
//
// Per harmonic, the update dW (all actuators) is first averaged over kShortS (5 ms) to
// remove its double-frequency part (e cos, e sin of a real tone), giving g; then
// v = 2 |<g>|^2 / <|g|^2> over twice tau_s, clamped to [floor, 1]: a steady gradient
// (ratio near 1) takes the full step, noise (ratio about 5 ms / tau_s) the floor.
#pragma once

#include <stdint.h>

#include "avc/config.h"

namespace avc {

class VariableStep {
public:
    void configure(float fs_hz, float tau_s, float floor, int n_actuators, int n_harmonics);
    // A new run: every harmonic starts at the full step.
    void restart();
    // The scale for harmonic n's update this sample, given that update (per actuator,
    // the (Uc, Us) increments before scaling).
    float scale(int n, const float* dc, const float* ds);
    float last(int n) const { return last_[n]; }
    int32_t multiplications_per_sample(int active_harmonics) const;

private:
    float short_alpha_ = 0.0f;
    float long_alpha_ = 0.0f;
    float floor_ = 1.0f;
    int n_actuators_ = 0;
    int n_harmonics_ = 0;
    float gc_[AVC_MAX_HARMONICS][AVC_MAX_ACTUATORS] = {};  // short average of the update
    float gs_[AVC_MAX_HARMONICS][AVC_MAX_ACTUATORS] = {};
    float mc_[AVC_MAX_HARMONICS][AVC_MAX_ACTUATORS] = {};  // long average of g
    float ms_[AVC_MAX_HARMONICS][AVC_MAX_ACTUATORS] = {};
    float power_[AVC_MAX_HARMONICS] = {};                   // long average of |g|^2
    float filled_[AVC_MAX_HARMONICS] = {};                  // weight the long averages gathered
    float last_[AVC_MAX_HARMONICS] = {};
};

}  // namespace avc
