// Online secondary-path estimate: Hann-weighted block lock-in, then one Kalman step per
// harmonic and block (docs/CONTROL.md section 8).
//
// Units: the filter works in units of the block phasors' noise variance R (R = 1), so
// only ratios are set: the path's prior is worth one block of dither (variance 1 / d^2),
// its random walk gives a memory of memory_blocks blocks (q = 1 / (N d)^2), and the
// disturbance walks by one noise deviation per block (q = 1). A dither step's response is
// then explained mostly by the path, not by a moved disturbance (with q = 100 the
// disturbance took 99 % of it and a table 150 degrees off was not corrected before the
// adaptation started). A disturbance that moves fast (a run-up through a resonance) leaks
// into the path estimate; the path's memory bounds how much.
// The block step runs in double: the coefficients can be 200 times the dither, and the
// covariance update subtracts numbers of that ratio squared.
#include "avc/path_tracker.hpp"

#include <math.h>

namespace avc {
namespace {

constexpr double kDisturbanceWalk = 1.0;
constexpr double kDisturbancePrior = 1e8;
constexpr float kHalfSqrt2 = 0.70710678f;
constexpr float kSettleShare = 0.4f;  // of each block, unweighted while the structure settles

inline uint32_t bit(int i) { return 1u << i; }

}  // namespace

void PathTracker::configure(int n_sensors, int n_actuators, int n_harmonics, uint32_t tracked,
                            const PathTrackerSettings& settings) {
    n_sensors_ = n_sensors;
    n_actuators_ = n_actuators;
    n_harmonics_ = n_harmonics;
    set_tracked(tracked);
    settings_ = settings;
    const double d = settings.dither_v > 0.0f ? static_cast<double>(settings.dither_v) : 1.0;
    const double n = settings.memory_blocks > 1.0f ? static_cast<double>(settings.memory_blocks) : 1.0;
    q_path_ = 1.0 / (n * n * d * d);
    p_path_0_ = 1.0 / (d * d);
    settle_samples_ = static_cast<uint32_t>(kSettleShare * static_cast<float>(settings.block_samples));
    window_.set_frequency(1.0, static_cast<double>(settings.block_samples - settle_samples_));
    for (int h = 0; h < AVC_MAX_HARMONICS; ++h) forget(h);
    restart();
}

void PathTracker::set_tracked(uint32_t tracked) {
    tracked_ = tracked & (bit(n_sensors_) - 1u);
    n_tracked_ = 0;
    for (int s = 0; s < n_sensors_; ++s) {
        if (tracked_ & bit(s)) tracked_sensor_[n_tracked_++] = s;
    }
    gate_index_ = 0;
    gate_count_ = 0;
    // Sums are kept by position in the list: the block under way is not used.
    ready_ = 0;
    active_all_ = 0;
    for (int h = 0; h < AVC_MAX_HARMONICS; ++h) {
        for (int s = 0; s < AVC_MAX_SENSORS; ++s) sum_ec_[h][s] = sum_es_[h][s] = 0.0f;
    }
    for (int k = 0; k < AVC_MAX_SENSORS; ++k) sensor_weight_[k] = 0.0f;
}

void PathTracker::restart() {
    window_.reset();
    sample_in_block_ = 0;
    blocks_ = 0;
    active_all_ = ~0u;
    ready_ = 0;
    weight_sum_ = 0.0f;
    for (int k = 0; k < AVC_MAX_SENSORS; ++k) sensor_weight_[k] = 0.0f;
    for (int h = 0; h < AVC_MAX_HARMONICS; ++h) {
        for (int s = 0; s < AVC_MAX_SENSORS; ++s) {
            sum_ec_[h][s] = sum_es_[h][s] = 0.0f;
        }
        for (int a = 0; a < AVC_MAX_ACTUATORS; ++a) sum_wc_[h][a] = sum_ws_[h][a] = 0.0f;
        // The disturbance is unknown again: a new run can start anywhere.
        p_re_[h][kStates - 1][kStates - 1] = kDisturbancePrior;
        for (int i = 0; i < kStates - 1; ++i) {
            p_re_[h][i][kStates - 1] = p_im_[h][i][kStates - 1] = 0.0;
            p_re_[h][kStates - 1][i] = p_im_[h][kStates - 1][i] = 0.0;
        }
    }
    new_dither();
}

void PathTracker::forget(int n) {
    for (int i = 0; i < kStates; ++i) {
        for (int j = 0; j < kStates; ++j) p_re_[n][i][j] = p_im_[n][i][j] = 0.0;
    }
    for (int a = 0; a < AVC_MAX_ACTUATORS; ++a) p_re_[n][a][a] = p_path_0_;
    p_re_[n][kStates - 1][kStates - 1] = kDisturbancePrior;
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) d_re_[n][s] = d_im_[n][s] = 0.0;
    ready_ &= ~bit(n);
}

void PathTracker::new_dither() {
    for (int n = 0; n < n_harmonics_; ++n) {
        for (int a = 0; a < n_actuators_; ++a) {
            // xorshift32: two fresh sign bits per actuator and harmonic.
            random_ ^= random_ << 13;
            random_ ^= random_ >> 17;
            random_ ^= random_ << 5;
            const float amplitude = kHalfSqrt2 * settings_.dither_v;
            dither_c_[n][a] = (random_ & 1u) ? amplitude : -amplitude;
            dither_s_[n][a] = (random_ & 2u) ? amplitude : -amplitude;
        }
    }
}

bool PathTracker::accumulate(const float* x, const float* c, const float* s, const float (*wc)[AVC_MAX_HARMONICS],
                             const float (*ws)[AVC_MAX_HARMONICS], uint32_t active, int only_sensor) {
    // The first part of a block lets the structure settle after the dither's step (a mode
    // at 0.2 % damping and 2.5 kHz decays with 32 ms); a Hann window sin^2(pi k / M) =
    // (1 - cos(2 pi k / M)) / 2 weighs the M samples after it.
    float w = 0.0f;
    if (sample_in_block_ >= settle_samples_) {
        float wcos, wsin;
        cos_sin(window_.phase(), wcos, wsin);
        window_.advance();
        w = 0.5f - 0.5f * wcos;
    }
    weight_sum_ += w;
    active_all_ &= active;
    // One sensor per sample, so that tracking costs what one sensor does whatever the
    // variant: the one given (switched error: the sensor adapting now), else the tracked
    // sensors in turn, one gate of about 1 ms each. Each sensor's phasor comes from its own
    // share of the block; the gating's lines (1 / (sensors x gate), 143 Hz for seven) lie
    // far outside the window's main lobe (17 Hz at 0.06 s) and are rejected by it.
    int first = gate_index_;
    int count = n_tracked_ > 0 ? 1 : 0;
    if (only_sensor >= 0) {
        count = 0;
        for (int k = 0; k < n_tracked_; ++k) {
            if (tracked_sensor_[k] == only_sensor) {
                first = k;
                count = 1;
            }
        }
    } else if (n_tracked_ > 0 && ++gate_count_ >= settings_.gate_samples) {
        gate_count_ = 0;
        gate_index_ = (gate_index_ + 1) % n_tracked_;
    }
    float xw[AVC_MAX_SENSORS];
    for (int k = first; k < first + count; ++k) {
        xw[k] = w * x[tracked_sensor_[k]];
        sensor_weight_[k] += w;
    }
    for (int n = 0; n < n_harmonics_; ++n) {
        if (!(active & bit(n))) continue;
        for (int k = first; k < first + count; ++k) {
            sum_ec_[n][k] += xw[k] * c[n];
            sum_es_[n][k] += xw[k] * s[n];
        }
        for (int a = 0; a < n_actuators_; ++a) {
            sum_wc_[n][a] += w * (wc[a][n] + dither_c_[n][a]);
            sum_ws_[n][a] += w * (ws[a][n] + dither_s_[n][a]);
        }
    }
    if (++sample_in_block_ < settings_.block_samples) return false;

    // Block done: E = 2 <e e^{-j theta}>_w, W = <Uc>_w - j <Us>_w.
    const float scale = weight_sum_ > 0.0f ? 1.0f / weight_sum_ : 0.0f;
    seen_ = 0;
    for (int k = 0; k < n_tracked_; ++k) {
        // A sensor with less than a tenth of the block's weight has no phasor this block.
        if (sensor_weight_[k] > 0.1f * weight_sum_) seen_ |= bit(k);
    }
    for (int n = 0; n < n_harmonics_; ++n) {
        for (int k = 0; k < n_tracked_; ++k) {
            const float sensor_scale = sensor_weight_[k] > 0.0f ? 1.0f / sensor_weight_[k] : 0.0f;
            e_re_[n][k] = 2.0f * sensor_scale * sum_ec_[n][k];
            e_im_[n][k] = -2.0f * sensor_scale * sum_es_[n][k];
            sum_ec_[n][k] = sum_es_[n][k] = 0.0f;
        }
        for (int a = 0; a < n_actuators_; ++a) {
            w_re_[n][a] = scale * sum_wc_[n][a];
            w_im_[n][a] = -scale * sum_ws_[n][a];
            sum_wc_[n][a] = sum_ws_[n][a] = 0.0f;
        }
    }
    ready_ = active_all_ & (bit(n_harmonics_) - 1u);
    active_all_ = ~0u;
    weight_sum_ = 0.0f;
    for (int k = 0; k < n_tracked_; ++k) sensor_weight_[k] = 0.0f;
    sample_in_block_ = 0;
    window_.reset();
    ++blocks_;
    new_dither();
    return true;
}

bool PathTracker::update(int n, float (*hc)[AVC_MAX_ACTUATORS], float (*hs)[AVC_MAX_ACTUATORS]) {
    if (!(ready_ & bit(n))) return false;
    ready_ &= ~bit(n);
    const int na = n_actuators_;
    const int m = na + 1;  // states: the paths of the actuators, then the disturbance
    double phi_re[kStates], phi_im[kStates];
    for (int a = 0; a < na; ++a) {
        phi_re[a] = w_re_[n][a];
        phi_im[a] = w_im_[n][a];
    }
    phi_re[na] = 1.0;
    phi_im[na] = 0.0;

    // Predicted covariance: the random walks of the paths and of the disturbance.
    double pr[kStates][kStates] = {};
    double pi[kStates][kStates] = {};
    for (int i = 0; i < m; ++i) {
        for (int j = 0; j < m; ++j) {
            pr[i][j] = p_re_[n][i][j];
            pi[i][j] = p_im_[n][i][j];
        }
    }
    for (int a = 0; a < na; ++a) pr[a][a] += q_path_;
    pr[na][na] += kDisturbanceWalk;

    // v = P phi*, S = phi^T v + 1 (real), gain K = v / S.
    double vr[kStates], vi[kStates];
    for (int i = 0; i < m; ++i) {
        vr[i] = vi[i] = 0.0;
        for (int j = 0; j < m; ++j) {
            // P_ij conj(phi_j)
            vr[i] += pr[i][j] * phi_re[j] + pi[i][j] * phi_im[j];
            vi[i] += pi[i][j] * phi_re[j] - pr[i][j] * phi_im[j];
        }
    }
    double s = 1.0;
    for (int i = 0; i < m; ++i) s += phi_re[i] * vr[i] - phi_im[i] * vi[i];
    const double inv_s = 1.0 / s;

    for (int k = 0; k < n_tracked_; ++k) {
        if (!(seen_ & bit(k))) continue;
        const int sensor = tracked_sensor_[k];
        // Innovation r = E - sum_a H W_a - D.
        double r_re = static_cast<double>(e_re_[n][k]) - d_re_[n][sensor];
        double r_im = static_cast<double>(e_im_[n][k]) - d_im_[n][sensor];
        for (int a = 0; a < na; ++a) {
            const double h_re = hc[sensor][a];
            const double h_im = hs[sensor][a];
            r_re -= h_re * phi_re[a] - h_im * phi_im[a];
            r_im -= h_re * phi_im[a] + h_im * phi_re[a];
        }
        for (int a = 0; a < na; ++a) {
            const double kr = vr[a] * inv_s, ki = vi[a] * inv_s;
            hc[sensor][a] = static_cast<float>(static_cast<double>(hc[sensor][a]) + kr * r_re - ki * r_im);
            hs[sensor][a] = static_cast<float>(static_cast<double>(hs[sensor][a]) + kr * r_im + ki * r_re);
        }
        const double kr = vr[na] * inv_s, ki = vi[na] * inv_s;
        d_re_[n][sensor] += kr * r_re - ki * r_im;
        d_im_[n][sensor] += kr * r_im + ki * r_re;
    }

    // P = P - v v^H / S, kept Hermitian with a positive diagonal against rounding.
    for (int i = 0; i < m; ++i) {
        for (int j = i; j < m; ++j) {
            // v_i conj(v_j)
            const double re = pr[i][j] - (vr[i] * vr[j] + vi[i] * vi[j]) * inv_s;
            const double im = pi[i][j] - (vi[i] * vr[j] - vr[i] * vi[j]) * inv_s;
            if (i == j) {
                const double floor_value = 1e-9 * (i == na ? 1.0 : p_path_0_);
                p_re_[n][i][i] = re > floor_value ? re : floor_value;
                p_im_[n][i][i] = 0.0;
            } else {
                p_re_[n][i][j] = re;
                p_im_[n][i][j] = im;
                p_re_[n][j][i] = re;
                p_im_[n][j][i] = -im;
            }
        }
    }
    return true;
}

int32_t PathTracker::multiplications_per_sample(int active_harmonics) const {
    // Window 2, sensor weighting, per harmonic 2 for the one sensor read and 2 per actuator.
    const int sensors = n_tracked_ > 0 ? 1 : 0;
    const int per_sample = 2 + sensors + active_harmonics * (2 * sensors + 2 * n_actuators_);
    // update(): P phi* 4 m^2, S 4 m, P update 3 m^2, per sensor 4 na + 4 (na + 1) + 2.
    const int m = n_actuators_ + 1;
    const int per_block = active_harmonics * (7 * m * m + 4 * m + n_tracked_ * (8 * n_actuators_ + 6));
    const int block = static_cast<int>(settings_.block_samples > 0 ? settings_.block_samples : 1);
    return per_sample + (per_block + block - 1) / block;
}

}  // namespace avc
