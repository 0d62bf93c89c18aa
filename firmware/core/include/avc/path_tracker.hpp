// Online estimate of the secondary path at each active harmonic while the controller
// runs (docs/CONTROL.md section 8).
//
// Per block of samples, two Hann-weighted lock-ins (one per half) give each tracked
// sensor's phasor E_s, its noise from the halves' difference, and the mean coefficient
// phasor W_a the block drove (dither included). A Kalman filter per harmonic and sensor
// estimates the path and the disturbance together from E_s = sum_a H_sa W_a + D_s: the
// path as a slow random walk (its memory a setting), the disturbance as a walk that
// follows the harmonic's frequency. A small known dither on the coefficients, new random
// signs every block, keeps the path identifiable once the coefficients have converged
// and stand still.
//
// Fixed-size state, no heap. accumulate() runs per sample; update() once per harmonic,
// sensor and block, spread by the caller over the samples after a block ends.
#pragma once

#include <stdint.h>

#include "avc/config.h"
#include "avc/oscillator.hpp"

namespace avc {

struct PathTrackerSettings {
    float dither_v;          // perturbation amplitude per actuator and harmonic (volts)
    uint32_t block_samples;  // samples per lock-in block
    float memory_blocks;     // the path estimate's memory, in blocks
    uint32_t gate_samples;   // samples each tracked sensor is read in turn
};

class PathTracker {
public:
    static constexpr int kStates = AVC_MAX_ACTUATORS + 1;

    // tracked: bit s for each sensor whose path is estimated.
    void configure(int n_sensors, int n_actuators, int n_harmonics, uint32_t tracked,
                   const PathTrackerSettings& settings);
    // The tracked sensors changed (one failed): the others' filters are kept (they are
    // held by sensor number); the block under way is not used.
    void set_tracked(uint32_t tracked);
    // A new run: blocks start again, the disturbances are unknown; the paths the
    // controller holds stay its prior.
    void restart();
    // Harmonic n's filters start afresh at its next block (its frequency jumped, it turned
    // on, a new table).
    void forget(int n);

    // The dither of harmonic n on actuator a in this block, in the (Uc, Us) form.
    float dither_c(int n, int a) const { return dither_c_[n][a]; }
    float dither_s(int n, int a) const { return dither_s_[n][a]; }

    // One sample: x the sensors, c/s the references, wc/ws the coefficients without the
    // dither ([actuator][harmonic]), active the harmonics that ran this sample, only_sensor
    // the one sensor read this sample (-1: every tracked sensor). Returns
    // true when this sample ended a block (its phasors are then ready for update()).
    bool accumulate(const float* x, const float* c, const float* s, const float (*wc)[AVC_MAX_HARMONICS],
                    const float (*ws)[AVC_MAX_HARMONICS], uint32_t active, int only_sensor = -1);

    // The Kalman step of harmonic n and tracked sensor k (0 .. n_tracked - 1) with the last
    // block. hc/hs [sensor][actuator] hold the path the controller uses; that sensor's row
    // receives the new estimate. Returns false when the block has nothing for them (the
    // harmonic was not active all the block, or the sensor was not read).
    // frequency_step_hz: how far the harmonic moved since its last block.
    bool update(int n, int k, float (*hc)[AVC_MAX_ACTUATORS], float (*hs)[AVC_MAX_ACTUATORS],
                float frequency_step_hz);
    // Harmonic n's block is used up; true if it had one.
    bool finish(int n);
    int n_tracked() const { return n_tracked_; }

    uint32_t blocks() const { return blocks_; }
    uint32_t tracked() const { return tracked_; }
    // Per-sample multiplications of accumulate() plus update()'s share per sample.
    int32_t multiplications_per_sample(int active_harmonics) const;

private:
    void new_dither();

    int n_sensors_ = 0;
    int n_actuators_ = 0;
    int n_harmonics_ = 0;
    uint32_t tracked_ = 0;
    int n_tracked_ = 0;
    int tracked_sensor_[AVC_MAX_SENSORS] = {};
    PathTrackerSettings settings_{};
    double memory_blocks_ = 1.0;
    uint32_t random_ = 0;  // seeded by restart()

    PhaseAccumulator window_;
    uint32_t sample_in_block_ = 0;
    uint32_t settle_samples_ = 0;
    uint32_t half_samples_ = 0;  // the measure window's middle
    int gate_index_ = 0;      // the tracked sensor read now
    uint32_t gate_count_ = 0;
    uint32_t blocks_ = 0;
    uint32_t active_all_ = 0;  // harmonics active through the whole block so far
    uint32_t ready_ = 0;       // harmonics whose finished block waits for update()
    float weight_sum_ = 0.0f;
    float sensor_weight_[AVC_MAX_SENSORS] = {};  // the block's weight each sensor was read with
    uint32_t seen_ = 0;                           // bit k: tracked sensor k has a phasor this block

    float dither_c_[AVC_MAX_HARMONICS][AVC_MAX_ACTUATORS] = {};
    float dither_s_[AVC_MAX_HARMONICS][AVC_MAX_ACTUATORS] = {};
    // Sums of this block, then the finished block's phasors.
    float sum_ec_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};
    float sum_es_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};
    double sum_wc_[AVC_MAX_HARMONICS][AVC_MAX_ACTUATORS] = {};
    double sum_ws_[AVC_MAX_HARMONICS][AVC_MAX_ACTUATORS] = {};
    float half_ec_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};  // the sums at the middle
    float half_es_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};
    float half_weight_[AVC_MAX_SENSORS] = {};
    float spread_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};   // |E1 - E2|^2 / 4, -1: none
    float e_re_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};
    float e_im_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};
    double w_re_[AVC_MAX_HARMONICS][AVC_MAX_ACTUATORS] = {};
    double w_im_[AVC_MAX_HARMONICS][AVC_MAX_ACTUATORS] = {};

    // Per harmonic and sensor (by sensor number, so that a failed sensor leaves the others'
    // filters where they are): the disturbance estimate, the covariance (Hermitian;
    // states: the actuators' paths, then the disturbance), the block noise variance, and
    // whether the filter starts afresh at its next block.
    double d_re_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};
    double d_im_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};
    double p_re_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS][kStates][kStates] = {};
    double p_im_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS][kStates][kStates] = {};
    double noise_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS] = {};
    uint32_t fresh_[AVC_MAX_HARMONICS] = {};
};

}  // namespace avc
