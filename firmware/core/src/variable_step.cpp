// Variable step size: the consistency of each harmonic's update (variable_step.hpp).
#include "avc/variable_step.hpp"

#include <math.h>

namespace avc {
namespace {
constexpr float kShortS = 0.005f;
constexpr float kGain = 2.0f;
}  // namespace

void VariableStep::configure(float fs_hz, float tau_s, float floor, int n_actuators, int n_harmonics) {
    short_alpha_ = 1.0f - expf(-1.0f / (kShortS * fs_hz));
    const float long_s = tau_s > 0.0f ? 2.0f * tau_s : 0.2f;
    long_alpha_ = 1.0f - expf(-1.0f / (long_s * fs_hz));
    floor_ = floor;
    n_actuators_ = n_actuators;
    n_harmonics_ = n_harmonics;
    restart();
}

void VariableStep::restart() {
    for (int n = 0; n < AVC_MAX_HARMONICS; ++n) {
        for (int a = 0; a < AVC_MAX_ACTUATORS; ++a) gc_[n][a] = gs_[n][a] = mc_[n][a] = ms_[n][a] = 0.0f;
        power_[n] = 0.0f;
        filled_[n] = 0.0f;
        last_[n] = 1.0f;
    }
}

float VariableStep::scale(int n, const float* dc, const float* ds) {
    float mean2 = 0.0f;
    float power = 0.0f;
    for (int a = 0; a < n_actuators_; ++a) {
        gc_[n][a] += short_alpha_ * (dc[a] - gc_[n][a]);
        gs_[n][a] += short_alpha_ * (ds[a] - gs_[n][a]);
        mc_[n][a] += long_alpha_ * (gc_[n][a] - mc_[n][a]);
        ms_[n][a] += long_alpha_ * (gs_[n][a] - ms_[n][a]);
        mean2 += mc_[n][a] * mc_[n][a] + ms_[n][a] * ms_[n][a];
        power += gc_[n][a] * gc_[n][a] + gs_[n][a] * gs_[n][a];
    }
    power_[n] += long_alpha_ * (power - power_[n]);
    // The long averages start from zero: divide by the weight they have gathered, so
    // that a run starting far from the optimum gets the full step from the first sample.
    filled_[n] += long_alpha_ * (1.0f - filled_[n]);
    float v = power_[n] > 0.0f ? kGain * mean2 / (power_[n] * filled_[n]) : 1.0f;
    if (!(v < 1.0f)) v = 1.0f;
    if (v < floor_) v = floor_;
    last_[n] = v;
    return v;
}

int32_t VariableStep::multiplications_per_sample(int active_harmonics) const {
    // Per actuator: two averages of two parts (4), two squares of two parts (4); per
    // harmonic the power and weight averages, the ratio and its gain (5), and the scaled
    // update (2 na).
    return active_harmonics * (n_actuators_ * 10 + 5);
}

}  // namespace avc
