// Online secondary-path estimate: Hann-weighted block lock-in, then one Kalman step per
// harmonic and block (docs/CONTROL.md section 8).
//
// One small Kalman filter per (harmonic, sensor), in physical units: the noise from the
// two half-blocks' spread, the path walking by 1 / N of itself per block, the disturbance
// by one dither response per block plus a third of itself per hertz the harmonic moved.
// The block step runs in double: the coefficients can be 400 times the dither, and the
// covariance update subtracts numbers of that ratio squared.
#include "avc/path_tracker.hpp"

#include <math.h>

namespace avc {
namespace {

constexpr double kNoiseAverage = 0.1;       // a block's weight in the noise estimate
constexpr double kDisturbancePerHz = 0.3;   // the disturbance's change per hertz, of itself
constexpr double kInnovationGate = 9.0;     // (3 deviations)^2: beyond it a step of the disturbance
constexpr double kDisturbanceWalk = 1.0;    // and per block at a fixed tone, in dither responses
constexpr float kHalfSqrt2 = 0.70710678f;
constexpr uint32_t kDitherSeed = 0x9e3779b9u;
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
    memory_blocks_ = settings.memory_blocks > 1.0f ? static_cast<double>(settings.memory_blocks) : 1.0;
    settle_samples_ = static_cast<uint32_t>(kSettleShare * static_cast<float>(settings.block_samples));
    half_samples_ = settle_samples_ + (settings.block_samples - settle_samples_) / 2;
    // Two Hann humps over the measure window: each half is a well-windowed lock-in of its
    // own (a plain half of one Hann window would leak the double-frequency part into it).
    window_.set_frequency(2.0, static_cast<double>(settings.block_samples - settle_samples_));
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
        for (int a = 0; a < AVC_MAX_ACTUATORS; ++a) sum_wc_[h][a] = sum_ws_[h][a] = 0.0;
        // The disturbance is unknown again (a new run can start anywhere): each filter
        // starts from the controller's paths at its next block.
        fresh_[h] = ~0u;
    }
    random_ = kDitherSeed;  // the same dither sequence after every start
    new_dither();
}

void PathTracker::forget(int n) {
    fresh_[n] = ~0u;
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
    // at 0.2 % damping and 2.5 kHz decays with 32 ms); two Hann windows
    // (1 - cos(4 pi k / M)) / 2 weigh the M samples after it, one per half.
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
            // In double: the coefficients can be 400 times the dither, whose share a float
            // sum over a block would round away.
            const double wd = w;
            sum_wc_[n][a] += wd * (static_cast<double>(wc[a][n]) + static_cast<double>(dither_c_[n][a]));
            sum_ws_[n][a] += wd * (static_cast<double>(ws[a][n]) + static_cast<double>(dither_s_[n][a]));
        }
    }
    ++sample_in_block_;
    if (sample_in_block_ == half_samples_) {
        // The first half of the measure window, kept (copies only): the two halves'
        // difference gives the block's noise without a model (the tone is in both).
        for (int n = 0; n < n_harmonics_; ++n) {
            for (int k = 0; k < n_tracked_; ++k) {
                half_ec_[n][k] = sum_ec_[n][k];
                half_es_[n][k] = sum_es_[n][k];
            }
        }
        for (int k = 0; k < n_tracked_; ++k) half_weight_[k] = sensor_weight_[k];
    }
    if (sample_in_block_ < settings_.block_samples) return false;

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
            // var(E) = |E1 - E2|^2 / 4: each half has half the weight (twice the variance).
            const float w1 = half_weight_[k];
            const float w2 = sensor_weight_[k] - w1;
            if (w1 > 0.0f && w2 > 0.0f) {
                const float dc = half_ec_[n][k] / w1 - (sum_ec_[n][k] - half_ec_[n][k]) / w2;
                const float ds = half_es_[n][k] / w1 - (sum_es_[n][k] - half_es_[n][k]) / w2;
                spread_[n][k] = (dc * dc + ds * ds);  // (2 dc)^2 / 4 per part
            } else {
                spread_[n][k] = -1.0f;
            }
            sum_ec_[n][k] = sum_es_[n][k] = 0.0f;
        }
        for (int a = 0; a < n_actuators_; ++a) {
            w_re_[n][a] = static_cast<double>(scale) * sum_wc_[n][a];
            w_im_[n][a] = -static_cast<double>(scale) * sum_ws_[n][a];
            sum_wc_[n][a] = sum_ws_[n][a] = 0.0;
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

bool PathTracker::update(int n, int k, float (*hc)[AVC_MAX_ACTUATORS], float (*hs)[AVC_MAX_ACTUATORS],
                         float frequency_step_hz) {
    if (!(ready_ & bit(n)) || k < 0 || k >= n_tracked_ || !(seen_ & bit(k))) return false;
    const int na = n_actuators_;
    const int m = na + 1;  // states: the paths of the actuators, then the disturbance
    const int sensor = tracked_sensor_[k];
    double phi_re[kStates], phi_im[kStates];
    for (int a = 0; a < na; ++a) {
        phi_re[a] = w_re_[n][a];
        phi_im[a] = w_im_[n][a];
    }
    phi_re[na] = 1.0;
    phi_im[na] = 0.0;
    double x_re[kStates], x_im[kStates];
    for (int a = 0; a < na; ++a) {
        x_re[a] = hc[sensor][a];
        x_im[a] = hs[sensor][a];
    }
    x_re[na] = d_re_[n][sensor];
    x_im[na] = d_im_[n][sensor];
    const double e_re = e_re_[n][k];
    const double e_im = e_im_[n][k];
    const double e2 = e_re * e_re + e_im * e_im;
    double path2 = 0.0;
    for (int a = 0; a < na; ++a) path2 += x_re[a] * x_re[a] + x_im[a] * x_im[a];
    // A path no smaller than a millionth of the row's, so that a zero in the table can move.
    const double path_floor = 1e-6 * path2 + 1e-30;

    double (*pr)[kStates] = p_re_[n][sensor];
    double (*pi)[kStates] = p_im_[n][sensor];
    if (fresh_[n] & bit(sensor)) {
        // First block: the disturbance is what the prior paths do not explain; the paths
        // are uncertain by their own size; the noise starts 40 dB below the signal.
        double r_re = e_re, r_im = e_im;
        for (int a = 0; a < na; ++a) {
            r_re -= x_re[a] * phi_re[a] - x_im[a] * phi_im[a];
            r_im -= x_re[a] * phi_im[a] + x_im[a] * phi_re[a];
        }
        d_re_[n][sensor] = r_re;
        d_im_[n][sensor] = r_im;
        for (int i = 0; i < m; ++i) {
            for (int j = 0; j < m; ++j) pr[i][j] = pi[i][j] = 0.0;
        }
        for (int a = 0; a < na; ++a) pr[a][a] = x_re[a] * x_re[a] + x_im[a] * x_im[a] + path_floor;
        pr[na][na] = e2 + 1e-30;
        noise_[n][sensor] = (spread_[n][k] > 0.0f ? static_cast<double>(spread_[n][k]) : 1e-4 * e2) + 1e-30;
        fresh_[n] &= ~bit(sensor);
        return true;
    }

    // Predicted covariance: each path walks by 1 / N of its size per block (N blocks of
    // memory), the disturbance by kDisturbanceWalk of its own.
    const double n_blocks = memory_blocks_;
    for (int a = 0; a < na; ++a) {
        pr[a][a] += (x_re[a] * x_re[a] + x_im[a] * x_im[a] + path_floor) / (n_blocks * n_blocks);
    }
    // The disturbance walks with the harmonic's frequency: still for a fixed tone, so that
    // the dither's small response pins the paths down; through a run-up by up to a third
    // of itself per hertz (a mode at 0.2 % damping and 2.5 kHz turns it by 180 degrees
    // over its 10 Hz half-power band), and the paths then learn more slowly.
    const double dither2 = static_cast<double>(settings_.dither_v) * static_cast<double>(settings_.dither_v);
    const double d2 = x_re[na] * x_re[na] + x_im[na] * x_im[na];
    const double moved = kDisturbancePerHz * static_cast<double>(frequency_step_hz);
    pr[na][na] += moved * moved * d2 + kDisturbanceWalk * kDisturbanceWalk * path2 * dither2 + 1e-30;

    // v = P phi*, S = phi^T v + R (real), gain K = v / S.
    double vr[kStates], vi[kStates];
    for (int i = 0; i < m; ++i) {
        vr[i] = vi[i] = 0.0;
        for (int j = 0; j < m; ++j) {
            vr[i] += pr[i][j] * phi_re[j] + pi[i][j] * phi_im[j];
            vi[i] += pi[i][j] * phi_re[j] - pr[i][j] * phi_im[j];
        }
    }
    double r_re = e_re, r_im = e_im;
    for (int i = 0; i < m; ++i) {
        r_re -= x_re[i] * phi_re[i] - x_im[i] * phi_im[i];
        r_im -= x_re[i] * phi_im[i] + x_im[i] * phi_re[i];
    }
    const double noise = noise_[n][sensor];
    double predicted = 0.0;
    for (int i = 0; i < m; ++i) predicted += phi_re[i] * vr[i] - phi_im[i] * vi[i];
    if (predicted < 0.0) predicted = 0.0;
    // An innovation far beyond what the filter expects (more than 3 deviations) is a step:
    // of the disturbance (a load change) or of the paths (a mode passing the tone). Either
    // may explain it: the disturbance's variance and the paths' grow by what each would
    // need to explain it alone, and the blocks that follow, with their dither, tell which.
    const double r2 = r_re * r_re + r_im * r_im;
    if (r2 > kInnovationGate * (predicted + noise)) {
        double w2 = 0.0;
        for (int a = 0; a < na; ++a) w2 += phi_re[a] * phi_re[a] + phi_im[a] * phi_im[a];
        const double path_add = w2 > 0.0 ? r2 / w2 : 0.0;
        for (int a = 0; a < na; ++a) pr[a][a] += path_add;
        pr[na][na] += r2;
        for (int i = 0; i < m; ++i) {
            vr[i] = vi[i] = 0.0;
            for (int j = 0; j < m; ++j) {
                vr[i] += pr[i][j] * phi_re[j] + pi[i][j] * phi_im[j];
                vi[i] += pi[i][j] * phi_re[j] - pr[i][j] * phi_im[j];
            }
        }
        predicted = 0.0;
        for (int i = 0; i < m; ++i) predicted += phi_re[i] * vr[i] - phi_im[i] * vi[i];
    }
    const double inv_s = 1.0 / (predicted + noise);
    for (int i = 0; i < m; ++i) {
        const double kr = vr[i] * inv_s, ki = vi[i] * inv_s;
        x_re[i] += kr * r_re - ki * r_im;
        x_im[i] += kr * r_im + ki * r_re;
    }
    for (int a = 0; a < na; ++a) {
        hc[sensor][a] = static_cast<float>(x_re[a]);
        hs[sensor][a] = static_cast<float>(x_im[a]);
    }
    d_re_[n][sensor] = x_re[na];
    d_im_[n][sensor] = x_im[na];

    // P = P - v v^H / S, kept Hermitian with a positive diagonal against rounding.
    for (int i = 0; i < m; ++i) {
        for (int j = i; j < m; ++j) {
            const double re = pr[i][j] - (vr[i] * vr[j] + vi[i] * vi[j]) * inv_s;
            const double im = pi[i][j] - (vi[i] * vr[j] - vr[i] * vi[j]) * inv_s;
            if (i == j) {
                const double floor_value = 1e-12 * (i == na ? e2 : path2) + 1e-30;
                pr[i][i] = re > floor_value ? re : floor_value;
                pi[i][i] = 0.0;
            } else {
                pr[i][j] = re;
                pi[i][j] = im;
                pr[j][i] = re;
                pi[j][i] = -im;
            }
        }
    }
    // The block noise: the two halves' spread, averaged over blocks (a model error, which
    // the innovation would carry, does not inflate it).
    if (spread_[n][k] > 0.0f) noise_[n][sensor] = noise + kNoiseAverage * (static_cast<double>(spread_[n][k]) - noise);
    return true;
}

bool PathTracker::finish(int n) {
    const bool was = (ready_ & bit(n)) != 0;
    ready_ &= ~bit(n);
    return was;
}

int32_t PathTracker::multiplications_per_sample(int active_harmonics) const {
    // Window 2, sensor weighting, per harmonic 2 for the one sensor read and 2 per actuator.
    const int sensors = n_tracked_ > 0 ? 1 : 0;
    const int per_sample = 2 + sensors + active_harmonics * (2 * sensors + 2 * n_actuators_);
    // update(), per harmonic and tracked sensor: the walks 4 na + 3, P phi* 4 m^2, S 2 m,
    // innovation 4 m, state 6 m, P update 3 m^2, noise 4.
    const int m = n_actuators_ + 1;
    const int per_block = active_harmonics * n_tracked_ * (7 * m * m + 12 * m + 4 * n_actuators_ + 8);
    const int block = static_cast<int>(settings_.block_samples > 0 ? settings_.block_samples : 1);
    return per_sample + (per_block + block - 1) / block;
}

}  // namespace avc
