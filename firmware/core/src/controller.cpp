// Narrowband FxLMS family: per-sample path and the per-frequency preparation behind it.
//
// Everything that depends only on the frequencies (interpolated paths, weights, mixing
// signs, step sizes) is prepared in refresh_harmonic(), so that step() is a handful of
// multiply-adds per (actuator, harmonic). With mu folded into the path coefficients,
// the SIMO gradient is g = (Ec cos - Es sin, Es cos + Ec sin) with Ec = sum_s e_s mu b_s hc_s,
// Es = sum_s e_s mu b_s hs_s: 2 ns + 4 multiplications instead of the 4 ns + 2 of a
// per-sensor filtered reference (both are sum_s b_s e_s r_san).
#include "avc/controller.hpp"

#include <math.h>

namespace avc {
namespace {

inline bool finite(float x) { return isfinite(x) != 0; }
inline uint32_t bit(int i) { return 1u << i; }

// Blocks of dither before a tracking controller adapts (docs/CONTROL.md section 8).
constexpr uint32_t kTrackingWarmupBlocks = 4;
constexpr float kTrackingGateS = 0.001f;  // each tracked sensor read in turn for this long
constexpr int32_t kNoTrackingBlock = AVC_MAX_HARMONICS * AVC_MAX_SENSORS;  // no finished block waits

// One sample of block demodulation: acc[k][n] += e[sensor k] (cos, sin)_n. NH fixed per
// instance, so the harmonics' phasors stay in registers and the sums stream through once.
template <int NH>
void demodulate_fixed(const float* e, const int32_t* sensors, int nd, const float* c, const float* s,
                      float (*acc)[AVC_MAX_SENSORS][2]) {
    float zr[NH][2];
#pragma GCC unroll 8
    for (int n = 0; n < NH; ++n) {
        zr[n][0] = c[n];
        zr[n][1] = s[n];
    }
    for (int k = 0; k < nd; ++k) {
        const float x = e[sensors[k]];
        float* __restrict a = &acc[0][k][0];
#pragma GCC unroll 8
        for (int n = 0; n < NH; ++n) {
            a[2 * AVC_MAX_SENSORS * n] += x * zr[n][0];
            a[2 * AVC_MAX_SENSORS * n + 1] += x * zr[n][1];
        }
    }
}

void demodulate(int nh, const float* e, const int32_t* sensors, int nd, const float* c, const float* s,
                float (*acc)[AVC_MAX_SENSORS][2]) {
    switch (nh) {
        case 1: demodulate_fixed<1>(e, sensors, nd, c, s, acc); break;
        case 2: demodulate_fixed<2>(e, sensors, nd, c, s, acc); break;
        case 3: demodulate_fixed<3>(e, sensors, nd, c, s, acc); break;
        case 4: demodulate_fixed<4>(e, sensors, nd, c, s, acc); break;
        case 5: demodulate_fixed<5>(e, sensors, nd, c, s, acc); break;
        case 6: demodulate_fixed<6>(e, sensors, nd, c, s, acc); break;
        case 7: demodulate_fixed<7>(e, sensors, nd, c, s, acc); break;
        default: demodulate_fixed<AVC_MAX_HARMONICS>(e, sensors, nd, c, s, acc); break;
    }
}

// The drive of one actuator, sum_n wc_n cos_n + ws_n sin_n, in the order of n; NH fixed per
// instance so the loop unrolls.
template <int NH>
float synthesize_fixed(const float* wc, const float* ws, const float* c, const float* s) {
    float acc = 0.0f;
#pragma GCC unroll 8
    for (int n = 0; n < NH; ++n) acc += wc[n] * c[n] + ws[n] * s[n];
    return acc;
}

float synthesize(int nh, const float* wc, const float* ws, const float* c, const float* s) {
    switch (nh) {
        case 1: return synthesize_fixed<1>(wc, ws, c, s);
        case 2: return synthesize_fixed<2>(wc, ws, c, s);
        case 3: return synthesize_fixed<3>(wc, ws, c, s);
        case 4: return synthesize_fixed<4>(wc, ws, c, s);
        case 5: return synthesize_fixed<5>(wc, ws, c, s);
        case 6: return synthesize_fixed<6>(wc, ws, c, s);
        case 7: return synthesize_fixed<7>(wc, ws, c, s);
        default: return synthesize_fixed<AVC_MAX_HARMONICS>(wc, ws, c, s);
    }
}

uint32_t ceil_samples(float seconds, float fs) {
    const float n = ceilf(seconds * fs - 1e-3f);
    return n < 1.0f ? 1u : static_cast<uint32_t>(n);
}

}  // namespace

void Controller::init() {
    cfg_ = default_config();
    switch_samples_ = 2;
    configured_ = false;
    state_ = AVC_STATE_IDLE;
    faults_ = 0;
    failed_ = 0;
    saturated_ = 0;
    samples_ = 0;
    multiplications_ = 0;
    rpm_ = 0.0f;
    output_gain_ = 0.0f;
    guard_ref_active_ = 0;
    guard_retake_ = false;
    for (int n = 0; n < AVC_MAX_HARMONICS; ++n) {
        harmonic_[n] = Harmonic{};
        harmonic_[n].phase.reset();
        guard_ref_hz_[n] = 0.0f;
    }
    reset_coefficients();
}

int32_t Controller::configure(const avc_config_t& cfg, const avc_table_t* secondary_path,
                              const avc_table_t* transmissibility, avc_error_t* err) {
    const int32_t code = validate(cfg, secondary_path, transmissibility, err);
    if (code != AVC_OK) return code;
    apply(cfg, secondary_path, transmissibility);
    return AVC_OK;
}

int32_t Controller::set_secondary_path(const avc_table_t& secondary_path, avc_error_t* err) {
    if (!configured_) {
        if (err != nullptr) *err = avc::make_error(AVC_ERR_NULL, "configuration");
        return AVC_ERR_NULL;
    }
    int32_t code = validate_table(&secondary_path, cfg_.n_sensors, cfg_.n_actuators, kSecondaryPath, err);
    if (code != AVC_OK) return code;
    // Fixed frequencies must still lie inside the new table.
    const FrequencyRange range{secondary_path.freqs_hz[0],
                               secondary_path.freqs_hz[secondary_path.n_points - 1]};
    code = validate_settings(cfg_, range, FrequencyRange{ratio_.first_hz(), ratio_.last_hz()}, err);
    if (code != AVC_OK) return code;
    path_.load(secondary_path, cfg_.n_sensors, cfg_.n_actuators);
    // A new table is a new starting point: what tracking learned was relative to the old.
    for (int n = 0; n < cfg_.n_harmonics; ++n) {
        clear_corrections(harmonic_[n]);
        harmonic_[n].correction_hz = 0.0f;
    }
    compute_loop_envelope();
    refresh_all();
    return AVC_OK;
}

void Controller::apply(const avc_config_t& cfg, const avc_table_t* secondary_path,
                       const avc_table_t* transmissibility) {
    const bool was_on = configured_ && (state_ == AVC_STATE_RUNNING || state_ == AVC_STATE_ARMING);
    cfg_ = cfg;
    // Expand the "0 means all" shorthands so the rest of the code sees explicit lists.
    if (cfg_.algorithm == AVC_ALGO_SWITCHED && cfg_.switch_count == 0) {
        cfg_.switch_count = cfg_.n_sensors;
        for (int q = 0; q < cfg_.n_sensors; ++q) cfg_.switch_order[q] = q;
    }
    if (cfg_.algorithm == AVC_ALGO_MIXED && cfg_.mix_group_count == 0) {
        cfg_.mix_group_count = 1;
        cfg_.mix_group_mask[0] = bit(cfg_.n_sensors) - 1u;
        cfg_.mix_reference[0] = 0;
    }
    path_.load(*secondary_path, cfg_.n_sensors, cfg_.n_actuators);
    if (cfg_.algorithm == AVC_ALGO_PROJECTED) ratio_.load(*transmissibility, 1, 1);

    const float fs = cfg_.fs_hz;
    const float dac_top = cfg_.amp_gain * cfg_.dac_vref;
    codes_per_volt_ = 4096.0f / dac_top;  // MCP4922: VOUT = VREF x D / 4096 (gain 1x)
    const float v_lo = cfg_.v_min;
    const float v_hi = cfg_.v_max < dac_top ? cfg_.v_max : dac_top;
    code_min_ = static_cast<int32_t>(ceilf(v_lo * codes_per_volt_ - 1e-4f));
    code_max_ = static_cast<int32_t>(floorf(v_hi * codes_per_volt_ + 1e-4f));
    if (code_min_ < 0) code_min_ = 0;
    if (code_max_ > 4095) code_max_ = 4095;
    code_idle_ = static_cast<int32_t>(cfg_.v_dc * codes_per_volt_ + 0.5f);
    if (code_idle_ < code_min_) code_idle_ = code_min_;
    if (code_idle_ > code_max_) code_idle_ = code_max_;
    u_low_ = static_cast<float>(code_min_) / codes_per_volt_ - cfg_.v_dc;
    u_high_ = static_cast<float>(code_max_) / codes_per_volt_ - cfg_.v_dc;
    if (u_low_ > 0.0f) u_low_ = 0.0f;
    if (u_high_ < 0.0f) u_high_ = 0.0f;
    u_peak_ = u_high_ < -u_low_ ? u_high_ : -u_low_;

    level_alpha_ = 1.0f - expf(-1.0f / (cfg_.level_average_s * fs));
    arming_samples_ = ceil_samples(cfg_.level_average_s, fs);
    // Projected: let the primary phasor tracker settle before the level is measured.
    arming_settle_ = cfg_.algorithm == AVC_ALGO_PROJECTED
                         ? ceil_samples(5.0f * cfg_.projected_average_s, fs)
                         : 0u;
    arming_samples_ += arming_settle_;
    guard_factor_ = powf(10.0f, cfg_.guard_margin_db / 10.0f);
    guard_samples_ = ceil_samples(cfg_.guard_time_s, fs);
    guard_phase_ = 0;
    fade_step_ = 1.0f / (cfg_.fade_time_s * fs);
    stuck_samples_ = ceil_samples(cfg_.stuck_time_s, fs);
    switch_samples_ = ceil_samples(cfg_.switch_period_s, fs);
    if (switch_samples_ < 2) switch_samples_ = 2;
    tracker_alpha_ = 1.0f - expf(-1.0f / (cfg_.projected_average_s * fs));

    configured_ = true;
    faults_ &= AVC_FAULT_BUS;  // a new configuration does not repair a bus
    failed_ = 0;
    saturated_ = 0;
    samples_ = 0;
    rpm_ = cfg_.reference_mode == AVC_REF_RPM ? cfg_.initial_rpm : 0.0f;
    gear_ = cfg_.initial_gear;
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) {
        level_[s] = 0.0f;
        level_before_[s] = 0.0f;
        stuck_count_[s] = 0;
    }
    stuck_mask_ = 0;
    virtual_level_ = 0.0f;
    virtual_level_before_ = 0.0f;
    for (int n = 0; n < AVC_MAX_HARMONICS; ++n) {
        harmonic_[n].active = false;
        harmonic_[n].dc = 0.0f;
        harmonic_[n].di = 0.0f;
    }
    update_masks();
    for (int n = 0; n < AVC_MAX_HARMONICS; ++n) {
        clear_corrections(harmonic_[n]);
        harmonic_[n].correction_hz = 0.0f;
    }
    if (tracking()) {
        const PathTrackerSettings settings{cfg_.tracking_dither_v, ceil_samples(cfg_.tracking_block_s, fs),
                                           cfg_.tracking_memory_s / cfg_.tracking_block_s,
                                           ceil_samples(kTrackingGateS, fs)};
        path_tracker_.configure(cfg_.n_sensors, cfg_.n_actuators, cfg_.n_harmonics, tracked_sensors(), settings);
    }
    tracking_next_ = kNoTrackingBlock;
    variable_ = cfg_.step_size == AVC_STEP_SIZE_VARIABLE;
    // The variable step's averages run once per update: at fs / update_block.
    if (variable_) {
        variable_step_.configure(fs / static_cast<float>(cfg_.update_block), cfg_.tau_s, cfg_.step_size_floor,
                                 cfg_.n_actuators, cfg_.n_harmonics);
    }
    compute_loop_envelope();
    reset_coefficients();
    refresh_all();
    if (was_on) {
        enable();
    } else {
        state_ = AVC_STATE_IDLE;
        output_gain_ = 0.0f;
    }
}

void Controller::set_rpm(float rpm) { set_operating_point(rpm, gear_); }

int32_t Controller::frequencies(float* hz) const {
    if (!configured_) return 0;
    for (int n = 0; n < cfg_.n_harmonics; ++n) hz[n] = harmonic_[n].f_hz;
    return cfg_.n_harmonics;
}

void Controller::set_operating_point(float rpm, int32_t gear) {
    if (!configured_ || cfg_.reference_mode != AVC_REF_RPM) return;
    if (!finite(rpm) || rpm < 0.0f) rpm = 0.0f;
    // A gear the gearbox does not have is "not known": its meshes cannot be named.
    if (gear < 0 || gear > cfg_.gearbox.n_gears) gear = 0;
    const bool new_gear = gear != gear_;
    rpm_ = rpm;
    gear_ = gear;
    if (new_gear) {
        for (int n = 0; n < cfg_.n_harmonics; ++n) refresh_harmonic(n);
        return;
    }
    // A speed that moves on: every harmonic's frequency (its phase increment) at once,
    // the path-dependent gains of one harmonic per call, in turn. The gains then lag by
    // at most n_harmonics calls, a fraction of a hertz on a run-up; a harmonic that turns
    // on or off is refreshed whole at once.
    for (int n = 0; n < cfg_.n_harmonics; ++n) retune_harmonic(n);
    const int n = static_cast<int>(next_refresh_ % static_cast<uint32_t>(cfg_.n_harmonics));
    ++next_refresh_;
    refresh_harmonic(n);
}

void Controller::retune_harmonic(int n) {
    Harmonic& h = harmonic_[n];
    const float fs = cfg_.fs_hz;
    const float f = harmonic_frequency_hz(cfg_, n, rpm_, gear_);
    bool active = f > 0.0f && f < 0.45f * fs && path_.locate(f).inside;
    if (active && cfg_.algorithm == AVC_ALGO_PROJECTED) active = ratio_.locate(f).inside;
    if (active != h.active) {
        refresh_harmonic(n);
        return;
    }
    h.f_hz = f;
    tune(n, active ? f : 0.0f);
    note_operating_point(n, f, active);
}

// The oscillator of a harmonic at a new frequency (0: off). The accumulators first take
// the samples they missed at the old frequencies, and the next sample's phasors come
// from them.
void Controller::tune(int n, float f_hz) {
    catch_up_phases();
    Harmonic& h = harmonic_[n];
    h.phase.set_frequency(f_hz, cfg_.fs_hz);
    cos_sin_precise(h.phase.increment(), rc_[n], rs_[n]);
}

void Controller::catch_up_phases() {
    if (phase_lag_ > 0) {
        for (int n = 0; n < cfg_.n_harmonics; ++n) harmonic_[n].phase.advance(static_cast<uint64_t>(phase_lag_));
        phase_lag_ = 0;
    }
    phasor_countdown_ = 0;
}

// A new operating point invalidates the guard's level before control: re-take it.
void Controller::note_operating_point(int n, float f, bool active) {
    if (cfg_.guard_retake_fraction > 0.0f && state_ == AVC_STATE_RUNNING) {
        const bool was = (guard_ref_active_ >> n) & 1u;
        const float ref = guard_ref_hz_[n];
        const float moved = ref > 0.0f ? fabsf(f - ref) / ref : 1.0f;
        if (was != active || (active && moved > cfg_.guard_retake_fraction)) guard_retake_ = true;
    }
}

// Tooth contacts per input-shaft revolution of harmonic n's mesh in a gear.
static float mesh_teeth(const avc_config_t& cfg, int n, int32_t gear) {
    const avc_gearbox_t& g = cfg.gearbox;
    switch (cfg.mesh[n]) {
        case AVC_MESH_GEAR:
            return gear >= 1 && gear <= g.n_gears ? g.pinion_teeth[gear - 1] : 0.0f;
        case AVC_MESH_FINAL:
            return gear >= 1 && gear <= g.n_gears
                       ? g.final_pinion_teeth * g.pinion_teeth[gear - 1] / g.wheel_teeth[gear - 1]
                       : 0.0f;
        default:
            return cfg.teeth;
    }
}

float harmonic_frequency_hz(const avc_config_t& cfg, int n, float rpm, int32_t gear) {
    if (cfg.reference_mode != AVC_REF_RPM) return cfg.fixed_hz[n];
    return cfg.orders[n] * mesh_teeth(cfg, n, gear) * rpm / 60.0f;
}

int32_t Controller::set_fixed_frequencies(const float* hz, int32_t count, avc_error_t* err) {
    if (!configured_ || hz == nullptr) {
        if (err != nullptr) *err = avc::make_error(AVC_ERR_NULL, "fixed_hz");
        return AVC_ERR_NULL;
    }
    if (count != cfg_.n_harmonics) {
        if (err != nullptr) *err = avc::make_error(AVC_ERR_SIZE, "fixed_hz");
        return AVC_ERR_SIZE;
    }
    // Validate a copy so that a rejected set leaves the running frequencies alone.
    avc_config_t probe = cfg_;
    probe.reference_mode = AVC_REF_FIXED;
    for (int n = 0; n < count; ++n) probe.fixed_hz[n] = hz[n];
    const int32_t code = validate_settings(probe, FrequencyRange{path_.first_hz(), path_.last_hz()},
                                           FrequencyRange{ratio_.first_hz(), ratio_.last_hz()}, err);
    if (code != AVC_OK) return code;
    cfg_.reference_mode = AVC_REF_FIXED;
    for (int n = 0; n < count; ++n) {
        cfg_.fixed_hz[n] = hz[n];
        refresh_harmonic(n);
    }
    return AVC_OK;
}

void Controller::enable() {
    if (!configured_) return;
    if (state_ == AVC_STATE_RUNNING || state_ == AVC_STATE_ARMING) return;
    reset_coefficients();
    // A new run starts clean; failed sensors stay failed, and a bus fault stays until it
    // is cleared (the output is shut down until then).
    faults_ &= AVC_FAULT_SENSOR_FAILED | AVC_FAULT_BUS;
    state_ = AVC_STATE_ARMING;
    arming_count_ = 0;
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) arming_sum_[s] = 0.0f;
    arming_virtual_sum_ = 0.0f;
    over_count_ = 0;
    output_gain_ = 0.0f;
    if (tracking()) path_tracker_.restart();
    if (variable_) variable_step_.restart();
    tracking_next_ = kNoTrackingBlock;
    if (!has_error_signal()) {
        faults_ |= AVC_FAULT_NO_ERROR_SENSOR;
        state_ = AVC_STATE_FAULTED;
    }
    if (faults_ & AVC_FAULT_BUS) state_ = AVC_STATE_FAULTED;
}

void Controller::disable() {
    if (!configured_) return;
    state_ = AVC_STATE_IDLE;
    output_gain_ = 0.0f;
    reset_coefficients();
}

void Controller::raise_fault(uint32_t fault) {
    faults_ |= fault;  // latched in every state, configured or not, until cleared
    if (!configured_) return;
    if (state_ != AVC_STATE_IDLE) state_ = AVC_STATE_FAULTED;
    output_gain_ = 0.0f;
    reset_coefficients();
}

void Controller::clear_faults() {
    faults_ = 0;
    failed_ = 0;
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) stuck_count_[s] = 0;
    stuck_mask_ = 0;
    if (configured_) refresh_all();
}

void Controller::reset_coefficients() {
    for (int a = 0; a < AVC_MAX_ACTUATORS; ++a) {
        for (int n = 0; n < AVC_MAX_HARMONICS; ++n) {
            wc_[a][n] = 0.0f;
            ws_[a][n] = 0.0f;
            for (int q = 0; q < AVC_MAX_SENSORS; ++q) {
                set_wc_[q][a][n] = 0.0f;
                set_ws_[q][a][n] = 0.0f;
            }
        }
    }
    saturated_ = 0;
    for (int n = 0; n < AVC_MAX_HARMONICS; ++n) clear_block(n);
    block_position_ = 0;
    switch_position_ = 0;
    switch_count_down_ = switch_samples_;
    if (configured_ && cfg_.algorithm == AVC_ALGO_SWITCHED) {
        // Start at the first usable sensor of the list.
        for (int q = 0; q < cfg_.switch_count; ++q) {
            if (sensor_usable(cfg_.switch_order[q])) {
                switch_position_ = q;
                break;
            }
        }
    }
}

void Controller::clear_harmonic_coefficients(int n) {
    clear_block(n);
    for (int a = 0; a < AVC_MAX_ACTUATORS; ++a) {
        wc_[a][n] = 0.0f;
        ws_[a][n] = 0.0f;
        for (int q = 0; q < AVC_MAX_SENSORS; ++q) {
            set_wc_[q][a][n] = 0.0f;
            set_ws_[q][a][n] = 0.0f;
        }
    }
}

bool Controller::sensor_usable(int s) const { return (usable_mask_ >> s) & 1u; }

bool Controller::has_error_signal() const {
    if (cfg_.algorithm == AVC_ALGO_PROJECTED) return sensor_usable(cfg_.projected_measured);
    return objective_mask_ != 0;
}

uint32_t Controller::objective_mask() const { return objective_mask_; }

// Sensors whose signals feed the algorithm, and the usable ones (failed sensors and the
// projected virtual sensor excluded); cached because the sample path reads them.
void Controller::update_masks() {
    const uint32_t all = bit(cfg_.n_sensors) - 1u;
    usable_mask_ = all & ~failed_;
    if (cfg_.algorithm == AVC_ALGO_PROJECTED) usable_mask_ &= ~bit(cfg_.projected_virtual);
    uint32_t mask = 0;
    switch (cfg_.algorithm) {
        case AVC_ALGO_SISO:
            mask = bit(cfg_.siso_sensor);
            break;
        case AVC_ALGO_SIMO:
            for (int s = 0; s < cfg_.n_sensors; ++s) {
                if (cfg_.weight_mode != AVC_WEIGHTS_GIVEN || cfg_.weights[s] > 0.0f) mask |= bit(s);
            }
            break;
        case AVC_ALGO_SWITCHED:
            for (int q = 0; q < cfg_.switch_count; ++q) mask |= bit(cfg_.switch_order[q]);
            break;
        case AVC_ALGO_MIXED:
            for (int g = 0; g < cfg_.mix_group_count; ++g) mask |= cfg_.mix_group_mask[g];
            break;
        default:
            mask = 0;  // projected: the guard watches the predicted virtual sensor
            break;
    }
    objective_mask_ = mask & ~failed_;
}

void Controller::compute_weights(const Harmonic& h, float* b) const {
    // b_s for the SIMO objective over usable sensors; mixed groups renormalise per group.
    float sum_a2 = 0.0f;
    float a2[AVC_MAX_SENSORS];
    for (int s = 0; s < cfg_.n_sensors; ++s) {
        a2[s] = 0.0f;
        for (int a = 0; a < cfg_.n_actuators; ++a) {
            a2[s] += h.hc[s][a] * h.hc[s][a] + h.hs[s][a] * h.hs[s][a];
        }
        if (sensor_usable(s)) sum_a2 += a2[s];
    }
    for (int s = 0; s < cfg_.n_sensors; ++s) {
        switch (cfg_.weight_mode) {
            case AVC_WEIGHTS_PATH:
                b[s] = sum_a2 > 0.0f ? sqrtf(a2[s]) / sum_a2 : 0.0f;
                break;
            case AVC_WEIGHTS_GIVEN:
                b[s] = cfg_.weights[s];
                break;
            default:
                b[s] = 1.0f;
                break;
        }
    }
}

void Controller::refresh_all() {
    flush_blocks();  // with the sensors they were gathered from
    update_masks();
    update_demodulation();
    for (int g = 0; g < cfg_.mix_group_count && cfg_.algorithm == AVC_ALGO_MIXED; ++g) {
        mix_size_[g] = 0;
        const uint32_t members = cfg_.mix_group_mask[g] & ~failed_;
        for (int s = 0; s < cfg_.n_sensors; ++s) {
            if (members & bit(s)) mix_members_[g][mix_size_[g]++] = s;
        }
    }
    for (int n = 0; n < cfg_.n_harmonics; ++n) refresh_harmonic(n);
    if (cfg_.algorithm == AVC_ALGO_SWITCHED && !sensor_usable(cfg_.switch_order[switch_position_])) {
        switch_sensor();
    }
    update_multiplications();
}

void Controller::refresh_harmonic(int n) {
    flush_block(n);
    Harmonic& h = harmonic_[n];
    const float fs = cfg_.fs_hz;
    const float f = harmonic_frequency_hz(cfg_, n, rpm_, gear_);
    const GridPosition at = path_.locate(f);
    bool active = f > 0.0f && f < 0.45f * fs && at.inside;
    GridPosition ratio_at{0, 0.0f, false};
    if (active && cfg_.algorithm == AVC_ALGO_PROJECTED) {
        ratio_at = ratio_.locate(f);
        active = ratio_at.inside;
    }
    h.f_hz = f;
    tune(n, active ? f : 0.0f);
    note_operating_point(n, f, active);
    if (!active) {
        // Switched off, not aliased: its drive stops and restarts from zero.
        if (h.active) clear_harmonic_coefficients(n);
        h.active = false;
        h.n_channels = 0;
        h.mu = 0.0f;
        h.step_limit = 1.0f;
        h.leak = 1.0f;
        h.leak_block = 1.0f;
        note_adapting();
        return;
    }
    // A harmonic that turns on starts its filters afresh (what they held is from before);
    // the learnt correction stays while the frequency is within its span.
    if (!h.active && tracking()) path_tracker_.forget(n);
    h.active = true;
    if (cfg_.algorithm == AVC_ALGO_PROJECTED) {
        const Complex t = ratio_.value(ratio_at, 0, 0);
        h.tc = t.re;
        h.ts = t.im;
    }
    load_path(h, n, at);
    derive_gains(n);
    note_adapting();
}

// The path harmonic n adapts with: the table at its frequency, plus what tracking learned
// there. A correction is kept while the frequency moves by less than kCorrectionSpan (a
// run-up walks it along); a jump (a gear change) starts the estimate again from the table.
namespace {
constexpr float kCorrectionSpan = 0.05f;
}  // namespace

void Controller::load_path(Harmonic& h, int n, const GridPosition& at) {
    const int ns = cfg_.n_sensors;
    const int na = cfg_.n_actuators;
    for (int s = 0; s < ns; ++s) {
        for (int a = 0; a < na; ++a) {
            const Complex v = path_.value(at, s, a);
            h.tab_c[s][a] = v.re;
            h.tab_s[s][a] = v.im;
        }
    }
    if (tracking() && !(fabsf(h.f_hz - h.correction_hz) <= kCorrectionSpan * h.correction_hz)) {
        clear_corrections(h);
        path_tracker_.forget(n);
        h.correction_hz = h.f_hz;
    }
    for (int s = 0; s < ns; ++s) {
        for (int a = 0; a < na; ++a) {
            h.hc[s][a] = h.tab_c[s][a] + h.corr_c[s][a];
            h.hs[s][a] = h.tab_s[s][a] + h.corr_s[s][a];
        }
    }
    if (tracking() && cfg_.algorithm == AVC_ALGO_PROJECTED) {
        // The virtual sensor is not there in operation: its path turns and scales as the
        // measured sensor's does, actuator by actuator (the same housing modes drift).
        const int p = cfg_.projected_measured;
        const int v = cfg_.projected_virtual;
        for (int a = 0; a < na; ++a) {
            const float tc = h.tab_c[p][a], ts = h.tab_s[p][a];
            const float t2 = tc * tc + ts * ts;
            if (!(t2 > 0.0f)) continue;
            const float rc = (h.hc[p][a] * tc + h.hs[p][a] * ts) / t2;
            const float rs = (h.hs[p][a] * tc - h.hc[p][a] * ts) / t2;
            h.hc[v][a] = h.tab_c[v][a] * rc - h.tab_s[v][a] * rs;
            h.hs[v][a] = h.tab_c[v][a] * rs + h.tab_s[v][a] * rc;
        }
    }
}

void Controller::clear_corrections(Harmonic& h) {
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) {
        for (int a = 0; a < AVC_MAX_ACTUATORS; ++a) h.corr_c[s][a] = h.corr_s[s][a] = 0.0f;
    }
    h.phase_error_deg = 0.0f;
}

// A finished tracking block of harmonic n: the estimate (in hc/hs of the tracked sensors)
// becomes the correction on top of the table, and the gains follow it.
void Controller::take_tracked_path(int n) {
    flush_block(n);
    Harmonic& h = harmonic_[n];
    const uint32_t tracked = path_tracker_.tracked();
    float dot_re = 0.0f;
    float dot_im = 0.0f;
    for (int s = 0; s < cfg_.n_sensors; ++s) {
        if (!(tracked & bit(s))) continue;
        for (int a = 0; a < cfg_.n_actuators; ++a) {
            h.corr_c[s][a] = h.hc[s][a] - h.tab_c[s][a];
            h.corr_s[s][a] = h.hs[s][a] - h.tab_s[s][a];
            // conj(table) estimate
            dot_re += h.tab_c[s][a] * h.hc[s][a] + h.tab_s[s][a] * h.hs[s][a];
            dot_im += h.tab_c[s][a] * h.hs[s][a] - h.tab_s[s][a] * h.hc[s][a];
        }
    }
    h.correction_hz = h.f_hz;
    h.phase_error_deg = atan2f(dot_im, dot_re) * 57.2957795f;
    const GridPosition at = path_.locate(h.f_hz);
    load_path(h, n, at);
    derive_gains(n);
    note_adapting();
}

void Controller::derive_gains(int n) {
    Harmonic& h = harmonic_[n];
    const int ns = cfg_.n_sensors;
    const int na = cfg_.n_actuators;
    const float fs = cfg_.fs_hz;
    float b[AVC_MAX_SENSORS];
    compute_weights(h, b);
    float a2[AVC_MAX_SENSORS];
    for (int s = 0; s < ns; ++s) {
        a2[s] = 0.0f;
        for (int a = 0; a < na; ++a) a2[s] += h.hc[s][a] * h.hc[s][a] + h.hs[s][a] * h.hs[s][a];
    }

    float denominator = 0.0f;  // sum_s b_s A_s^2 of docs/CONTROL.md section 5
    h.n_channels = 0;
    switch (cfg_.algorithm) {
        case AVC_ALGO_SISO: {
            const int s = cfg_.siso_sensor;
            if (sensor_usable(s)) {
                h.channel_sensor[0] = s;
                for (int a = 0; a < na; ++a) {
                    h.kc[0][a] = h.hc[s][a];
                    h.ks[0][a] = h.hs[s][a];
                }
                h.n_channels = 1;
                denominator = a2[s];
            }
            break;
        }
        case AVC_ALGO_SIMO:
            for (int s = 0; s < ns; ++s) {
                if (!sensor_usable(s) || !(b[s] > 0.0f)) continue;
                const int j = h.n_channels++;
                h.channel_sensor[j] = s;
                for (int a = 0; a < na; ++a) {
                    h.kc[j][a] = b[s] * h.hc[s][a];
                    h.ks[j][a] = b[s] * h.hs[s][a];
                }
                denominator += b[s] * a2[s];
            }
            break;
        case AVC_ALGO_SWITCHED: {
            int usable = 0;
            for (int q = 0; q < cfg_.switch_count; ++q) {
                const int s = cfg_.switch_order[q];
                h.channel_sensor[q] = s;
                for (int a = 0; a < na; ++a) {
                    h.kc[q][a] = h.hc[s][a];
                    h.ks[q][a] = h.hs[s][a];
                }
                if (sensor_usable(s)) {
                    denominator += a2[s];
                    ++usable;
                }
            }
            h.n_channels = cfg_.switch_count;
            // The sum of the sets converges at the mean rate of the list.
            if (usable > 0) denominator /= static_cast<float>(usable);
            break;
        }
        case AVC_ALGO_MIXED:
            for (int g = 0; g < cfg_.mix_group_count; ++g) {
                const uint32_t members = cfg_.mix_group_mask[g] & ~failed_;
                // Path weights normalise over the group's own members.
                float group_a2 = 0.0f;
                for (int s = 0; s < ns; ++s) {
                    if (members & bit(s)) group_a2 += a2[s];
                }
                int ref = cfg_.mix_reference[g];
                if (!(members & bit(ref))) {
                    for (ref = 0; ref < ns && !(members & bit(ref)); ++ref) {
                    }
                }
                float hmc[AVC_MAX_ACTUATORS] = {};
                float hms[AVC_MAX_ACTUATORS] = {};
                for (int s = 0; s < ns; ++s) {
                    h.mix[g][s] = 0.0f;
                    if (!(members & bit(s))) continue;
                    float weight = b[s];
                    if (cfg_.weight_mode == AVC_WEIGHTS_PATH) {
                        weight = group_a2 > 0.0f ? sqrtf(a2[s]) / group_a2 : 0.0f;
                    }
                    float sign = 1.0f;
                    if (cfg_.mix_sign_mode == AVC_MIX_SIGNS_GIVEN) {
                        sign = cfg_.mix_signs[g][s];
                    } else {
                        // Flip a sensor more than 90 degrees from the reference:
                        // Re(sum_a H_sa conj(H_ref,a)) < 0.
                        float dot = 0.0f;
                        for (int a = 0; a < na; ++a) {
                            dot += h.hc[s][a] * h.hc[ref][a] + h.hs[s][a] * h.hs[ref][a];
                        }
                        sign = dot < 0.0f ? -1.0f : 1.0f;
                    }
                    h.mix[g][s] = sign * weight;
                    for (int a = 0; a < na; ++a) {
                        hmc[a] += h.mix[g][s] * h.hc[s][a];
                        hms[a] += h.mix[g][s] * h.hs[s][a];
                    }
                }
                for (int a = 0; a < na; ++a) {
                    h.kc[g][a] = hmc[a];
                    h.ks[g][a] = hms[a];
                    denominator += hmc[a] * hmc[a] + hms[a] * hms[a];
                }
            }
            h.n_channels = cfg_.mix_group_count;
            break;
        case AVC_ALGO_PROJECTED: {
            const int v = cfg_.projected_virtual;
            for (int a = 0; a < na; ++a) {
                h.kc[0][a] = h.hc[v][a];
                h.ks[0][a] = h.hs[v][a];
            }
            h.n_channels = sensor_usable(cfg_.projected_measured) ? 1 : 0;
            denominator = a2[v];
            break;
        }
        default:
            break;
    }

    if (cfg_.tau_s > 0.0f) {
        h.mu = denominator > 0.0f ? 2.0f / (cfg_.tau_s * fs * denominator) : 0.0f;
    } else {
        h.mu = cfg_.mu;
    }
    for (int j = 0; j < h.n_channels; ++j) {
        for (int a = 0; a < na; ++a) {
            h.kc[j][a] *= h.mu;
            h.ks[j][a] *= h.mu;
        }
    }
    if (cfg_.tau_s > 0.0f && cfg_.step_normalisation == AVC_STEP_MATRIX && na > 1) normalise_directions(h);
    limit_step(h);
    h.leak = 1.0f - h.mu * cfg_.leakage;
    if (h.leak < 0.0f) h.leak = 0.0f;
    h.leak_block = powf(h.leak, static_cast<float>(cfg_.update_block));
}

// Averaged over a period, the update moves the coefficients by dW = -A (W - W*) per sample,
// A = 1/2 sum_j conj(k_j)^T p_j (n_actuators square; k_j the gradient coefficients of error
// channel j with mu folded in, p_j the path row that channel's error responds to). The
// scalar mu gives A's eigenvalues the sum 2 / (tau_s fs): with unequal actuators the weak
// direction is slow by the condition number. Multiplying the gradient coefficients by
// M = c conj(A^-1), c = 1 / (tau_s fs), makes A = c I: every direction converges with
// tau_s, and step() is unchanged (docs/CONTROL.md section 5). A is Hermitian positive
// semidefinite; its smallest eigenvalue is floored at kConditionFloor of its trace, so a
// direction no actuator reaches is left as slow as the scalar step makes it.
namespace {
constexpr float kConditionFloor = 1e-4f;
}  // namespace

void Controller::normalise_directions(Harmonic& h) {
    const int na = cfg_.n_actuators;
    // A for two actuators (the most the core drives): [[a00, a01], [conj(a01), a11]].
    float a00 = 0.0f, a11 = 0.0f, a01_re = 0.0f, a01_im = 0.0f;
    int used = 0;
    for (int j = 0; j < h.n_channels; ++j) {
        float pc[AVC_MAX_ACTUATORS] = {};
        float ps[AVC_MAX_ACTUATORS] = {};
        if (cfg_.algorithm == AVC_ALGO_MIXED) {
            for (int s = 0; s < cfg_.n_sensors; ++s) {
                for (int a = 0; a < na; ++a) {
                    pc[a] += h.mix[j][s] * h.hc[s][a];
                    ps[a] += h.mix[j][s] * h.hs[s][a];
                }
            }
        } else {
            const int s = cfg_.algorithm == AVC_ALGO_PROJECTED ? cfg_.projected_virtual : h.channel_sensor[j];
            if (cfg_.algorithm == AVC_ALGO_SWITCHED && !sensor_usable(s)) continue;
            for (int a = 0; a < na; ++a) {
                pc[a] = h.hc[s][a];
                ps[a] = h.hs[s][a];
            }
        }
        // conj(k_a) p_b = (kc_a - j ks_a)(pc_b + j ps_b)
        a00 += h.kc[j][0] * pc[0] + h.ks[j][0] * ps[0];
        a11 += h.kc[j][1] * pc[1] + h.ks[j][1] * ps[1];
        a01_re += h.kc[j][0] * pc[1] + h.ks[j][0] * ps[1];
        a01_im += h.kc[j][0] * ps[1] - h.ks[j][0] * pc[1];
        ++used;
    }
    if (used == 0) return;
    const float share = cfg_.algorithm == AVC_ALGO_SWITCHED ? 0.5f / static_cast<float>(used) : 0.5f;
    a00 *= share;
    a11 *= share;
    a01_re *= share;
    a01_im *= share;
    const float trace = a00 + a11;
    if (!(trace > 0.0f)) return;
    const float floor = kConditionFloor * trace;
    a00 += floor;
    a11 += floor;
    const float det = a00 * a11 - (a01_re * a01_re + a01_im * a01_im);
    if (!(det > 0.0f)) return;
    // conj(A^-1) = [[a11, -conj(conj(a01))], ...] / det: A^-1 = [[a11, -a01], [-conj(a01), a00]] / det.
    const float c = 1.0f / (cfg_.tau_s * cfg_.fs_hz * det);
    // M = c conj(A^-1): M00 = c a11, M11 = c a00, M01 = -c conj(a01), M10 = -c a01.
    const float m00 = c * a11;
    const float m11 = c * a00;
    const float m01_re = -c * a01_re, m01_im = c * a01_im;
    const float m10_re = -c * a01_re, m10_im = -c * a01_im;
    for (int j = 0; j < h.n_channels; ++j) {
        const float k0c = h.kc[j][0], k0s = h.ks[j][0];
        const float k1c = h.kc[j][1], k1s = h.ks[j][1];
        // k'_a = sum_b M_ab k_b (complex k = kc + j ks)
        h.kc[j][0] = m00 * k0c + (m01_re * k1c - m01_im * k1s);
        h.ks[j][0] = m00 * k0s + (m01_re * k1s + m01_im * k1c);
        h.kc[j][1] = (m10_re * k0c - m10_im * k0s) + m11 * k1c;
        h.ks[j][1] = (m10_re * k0s + m10_im * k0c) + m11 * k1s;
    }
}

// The narrowband update of one harmonic is, from the errors to the drive, a linear
// controller C(w) = (M / 2) (1 / (e^{j(w - w0)} - 1) + 1 / (e^{j(w + w0)} - 1)) with M the
// error-to-gradient map (mu folded in). With mu normalised at w0, a path that is weak
// there (a run-up's low speeds, 60-90 dB below the housing's strongest mode) makes M
// large, and the loop H(w) C(w) at a strong mode elsewhere exceeds 1: the drive rings
// there. Small gain: ||H(w)|| ||M|| k(w, w0) / 2 <= kMaxLoopGain keeps it stable; the
// step is cut to meet it, and convergence at that frequency is slower by the same share.
namespace {
constexpr float kMaxLoopGain = 0.5f;
constexpr float kTwoPi = 6.28318530718f;

// 1 / |2 sin((w_i - w0) / 2)| + 1 / |2 sin((w_i + w0) / 2)| from half-angle sines and cosines.
inline float update_gain(float si, float ci, float s0, float c0) {
    const float minus = fabsf(2.0f * (si * c0 - ci * s0));
    const float plus = fabsf(2.0f * (si * c0 + ci * s0));
    return 1.0f / (minus > 1e-9f ? minus : 1e-9f) + 1.0f / (plus > 1e-9f ? plus : 1e-9f);
}
}  // namespace

void Controller::compute_loop_envelope() {
    for (int b = 0; b < kLoopBands; ++b) {
        loop_band_[b] = LoopBand{};
        near_first_[b] = 0;
        near_end_[b] = 0;
    }
    const int32_t n = path_.points();
    if (n < 2) return;
    const float fs = cfg_.fs_hz;
    const int na = cfg_.n_actuators;
    loop_band_lo_hz_ = path_.first_hz();
    loop_band_width_hz_ = (path_.last_hz() - path_.first_hz()) / static_cast<float>(kLoopBands);
    // Within ten adaptation bandwidths (1 / (2 pi tau)) of its tone the update is the
    // designed loop, H there close to the table's value at the tone: not out of band.
    const float tau = cfg_.tau_s > 0.0f ? cfg_.tau_s : 0.05f;
    float guard_hz = 10.0f / (kTwoPi * tau);
    if (guard_hz < 5.0f) guard_hz = 5.0f;
    loop_guard_hz_ = guard_hz;
    // The loop closes only through the sensors the update reads: the objective's, one at
    // a time for switched error, the measured sensor for projected error.
    uint32_t reads = objective_mask_;
    if (cfg_.algorithm == AVC_ALGO_PROJECTED) reads = bit(cfg_.projected_measured);
    const bool one_at_a_time = cfg_.algorithm == AVC_ALGO_SWITCHED;
    // Half-angle sines and cosines of the band edges, once per table (not once per point).
    float edge_s[kLoopBands + 1];
    float edge_c[kLoopBands + 1];
    for (int b = 0; b <= kLoopBands; ++b) {
        const float half_0 = 0.5f * kTwoPi * (loop_band_lo_hz_ + static_cast<float>(b) * loop_band_width_hz_) / fs;
        edge_s[b] = sinf(half_0);
        edge_c[b] = cosf(half_0);
    }
    for (int32_t i = 0; i < n; ++i) {
        const float fi = path_.frequency_hz(i);
        // ||H|| over the sensors read (the largest single row for switched), and each
        // actuator's column over the same sensors.
        float norm = 0.0f;
        float column[AVC_MAX_ACTUATORS] = {};
        for (int s = 0; s < cfg_.n_sensors; ++s) {
            if (!(reads & bit(s))) continue;
            const float row = path_.row_norm(i, s, na);
            norm = one_at_a_time ? (row > norm ? row : norm) : norm + row * row;
            for (int a = 0; a < na; ++a) {
                const float m = path_.magnitude_at(i, s, a);
                column[a] = one_at_a_time ? (m > column[a] ? m : column[a]) : column[a] + m * m;
            }
        }
        if (!one_at_a_time) {
            norm = sqrtf(norm);
            for (int a = 0; a < na; ++a) column[a] = sqrtf(column[a]);
        }
        const float half_i = 0.5f * kTwoPi * fi / fs;
        const float si = sinf(half_i);
        const float ci = cosf(half_i);
        point_s_[i] = si;
        point_c_[i] = ci;
        float* gram = point_gram_[i];
        gram[0] = gram[1] = gram[2] = gram[3] = 0.0f;
        if (one_at_a_time) {
            // Switched error reads one sensor at a time: the largest row's norm and each
            // actuator's largest column entry, for the two bounds (limit_step).
            gram[0] = norm * norm;
            gram[2] = column[0];
            gram[3] = na > 1 ? column[1] : 0.0f;
        } else {
            for (int s = 0; s < cfg_.n_sensors; ++s) {
                if (!(reads & bit(s))) continue;
                const float m0 = path_.magnitude_at(i, s, 0);
                gram[0] += m0 * m0;
                if (na > 1) {
                    const float m1 = path_.magnitude_at(i, s, 1);
                    const float dphi = path_.phase_at(i, s, 0) - path_.phase_at(i, s, 1);
                    gram[1] += m1 * m1;
                    gram[2] += m0 * m1 * cosf(dphi);  // conj(h_s0) h_s1, row s
                    gram[3] -= m0 * m1 * sinf(dphi);
                }
            }
        }
        for (int b = 0; b < kLoopBands; ++b) {
            const float lo = loop_band_lo_hz_ + static_cast<float>(b) * loop_band_width_hz_;
            const float hi = lo + loop_band_width_hz_;
            if (fi > lo - guard_hz && fi < hi + guard_hz) {
                // Near the band: judged one by one at the harmonic's frequency (limit_step).
                if (near_end_[b] == 0) near_first_[b] = i;
                near_end_[b] = i + 1;
                continue;
            }
            if (!(norm > 0.0f)) continue;
            // The band's edges bound k over every tone inside it: the nearer edge for the
            // difference term; the sum term is largest at one of the two edges.
            const float k_lo = update_gain(si, ci, edge_s[b], edge_c[b]);
            const float k_hi = update_gain(si, ci, edge_s[b + 1], edge_c[b + 1]);
            const float worst = k_lo > k_hi ? k_lo : k_hi;
            LoopBand& band = loop_band_[b];
            // Keep the strongest points whole; a point that loses its place joins the rest.
            float score = norm * worst;
            float s_i = si, c_i = ci, norm_i = norm;
            float column_i[AVC_MAX_ACTUATORS];
            for (int a = 0; a < na; ++a) column_i[a] = column[a];
            if (band.n_candidates < kLoopCandidates) {
                const int c = band.n_candidates++;
                band.candidate_s[c] = s_i;
                band.candidate_c[c] = c_i;
                band.candidate_norm[c] = norm_i;
                band.candidate_score[c] = score;
                for (int a = 0; a < na; ++a) band.candidate_column[c][a] = column_i[a];
                continue;
            }
            int weakest = 0;
            for (int c = 1; c < kLoopCandidates; ++c) {
                if (band.candidate_score[c] < band.candidate_score[weakest]) weakest = c;
            }
            if (score > band.candidate_score[weakest]) {
                const int c = weakest;
                const float out_score = band.candidate_score[c];
                const float out_norm = band.candidate_norm[c];
                float out_column[AVC_MAX_ACTUATORS];
                for (int a = 0; a < na; ++a) out_column[a] = band.candidate_column[c][a];
                band.candidate_s[c] = s_i;
                band.candidate_c[c] = c_i;
                band.candidate_norm[c] = norm_i;
                band.candidate_score[c] = score;
                for (int a = 0; a < na; ++a) band.candidate_column[c][a] = column_i[a];
                score = out_score;
                norm_i = out_norm;
                for (int a = 0; a < na; ++a) column_i[a] = out_column[a];
            }
            const float ratio = score / norm_i;  // k at the worst edge of the point that joins the rest
            if (score > band.rest_norm) band.rest_norm = score;
            for (int a = 0; a < na; ++a) {
                const float bound = column_i[a] * ratio;
                if (bound > band.rest_column[a]) band.rest_column[a] = bound;
            }
        }
    }
}

void Controller::gradient_gram(const Harmonic& h, float& n11, float& n22, float& n12_re, float& n12_im) const {
    // Returns the Gram of K, K's entry (a, j) channel j's complex gradient coefficient
    // for actuator a, kc + j ks, times what the channel reads: n[a][b] = sum_j K_aj
    // conj(K_bj). The loop's error-to-drive map is M = conj(K) (adapt(): the update
    // applies conj(E) e^{-j theta}), so M M^H = conj(n): limit_step uses n12's conjugate.
    const int na = cfg_.n_actuators;
    n11 = n22 = n12_re = n12_im = 0.0f;
    if (cfg_.algorithm == AVC_ALGO_MIXED) {
        for (int s = 0; s < cfg_.n_sensors; ++s) {
            float r0 = 0.0f, i0 = 0.0f, r1 = 0.0f, i1 = 0.0f;
            for (int j = 0; j < h.n_channels; ++j) {
                r0 += h.kc[j][0] * h.mix[j][s];
                i0 += h.ks[j][0] * h.mix[j][s];
                if (na > 1) {
                    r1 += h.kc[j][1] * h.mix[j][s];
                    i1 += h.ks[j][1] * h.mix[j][s];
                }
            }
            n11 += r0 * r0 + i0 * i0;
            n22 += r1 * r1 + i1 * i1;
            n12_re += r0 * r1 + i0 * i1;  // (r0 + j i0)(r1 - j i1)
            n12_im += i0 * r1 - r0 * i1;
        }
        return;
    }
    for (int j = 0; j < h.n_channels; ++j) {
        const float reads = cfg_.algorithm == AVC_ALGO_PROJECTED ? h.tc * h.tc + h.ts * h.ts : 1.0f;
        const float r0 = h.kc[j][0], i0 = h.ks[j][0];
        const float r1 = na > 1 ? h.kc[j][1] : 0.0f, i1 = na > 1 ? h.ks[j][1] : 0.0f;
        n11 += (r0 * r0 + i0 * i0) * reads;
        n22 += (r1 * r1 + i1 * i1) * reads;
        n12_re += (r0 * r1 + i0 * i1) * reads;
        n12_im += (i0 * r1 - r0 * i1) * reads;
    }
}

void Controller::limit_step(Harmonic& h) {
    h.step_limit = 1.0f;
    if (!(loop_band_width_hz_ > 0.0f) || h.n_channels == 0) return;
    int b = static_cast<int>((h.f_hz - loop_band_lo_hz_) / loop_band_width_hz_);
    if (b < 0) b = 0;
    if (b >= kLoopBands) b = kLoopBands - 1;
    const LoopBand& band = loop_band_[b];
    const int na = cfg_.n_actuators;
    // Two bounds on ||H(w) M||, M the gradient coefficients times the norm of what each
    // channel reads: ||H|| ||M||, and sum_a ||h_a|| ||m_a|| over the actuators' columns h_a
    // and M's rows m_a (H M = sum_a h_a m_a). The second is far tighter when the matrix step
    // gives a weak actuator a large gain: its path is weak out of band too. Take the smaller.
    // Switched error adapts one list position at a time: its channels' largest gains.
    // Switched error adapts one list position at a time: its channels' largest gains.
    // Otherwise ||M||^2 and ||m_a||^2 are the trace and diagonal of N = M M^H, which the
    // band's own points need whole (mixed error: the groups may share sensors, so M's row
    // a is sum_j k_ja mix_j, formed exactly in gradient_gram).
    const bool one_at_a_time = cfg_.algorithm == AVC_ALGO_SWITCHED;
    float m2 = 0.0f;
    float row[AVC_MAX_ACTUATORS] = {};
    float n11 = 0.0f, n22 = 0.0f, n12_re = 0.0f, n12_im = 0.0f;
    if (one_at_a_time) {
        for (int j = 0; j < h.n_channels; ++j) {
            float k2 = 0.0f;
            for (int a = 0; a < na; ++a) {
                const float ka2 = h.kc[j][a] * h.kc[j][a] + h.ks[j][a] * h.ks[j][a];
                k2 += ka2;
                if (ka2 > row[a]) row[a] = ka2;
            }
            if (k2 > m2) m2 = k2;
        }
    } else {
        gradient_gram(h, n11, n22, n12_re, n12_im);
        row[0] = n11;
        if (na > 1) row[1] = n22;
        m2 = n11 + n22;
    }
    const float m = sqrtf(m2);
    for (int a = 0; a < na; ++a) row[a] = sqrtf(row[a]);
    // The band's other points at its worst edge; its strongest at this very frequency.
    // (At the frequency of the last refresh: on a run-up a harmonic's gains are refreshed
    // one harmonic per speed update, so the limit lags the tone by that much.)
    float product_gain = m * band.rest_norm;
    float column_gain = 0.0f;
    for (int a = 0; a < na; ++a) column_gain += row[a] * band.rest_column[a];
    const float half_0 = 0.5f * kTwoPi * h.f_hz / cfg_.fs_hz;
    const float s0 = sinf(half_0);
    const float c0 = cosf(half_0);
    for (int c = 0; c < band.n_candidates; ++c) {
        const float k = update_gain(band.candidate_s[c], band.candidate_c[c], s0, c0);
        const float product = m * band.candidate_norm[c] * k;
        if (product > product_gain) product_gain = product;
        float column = 0.0f;
        for (int a = 0; a < na; ++a) column += row[a] * band.candidate_column[c][a];
        column *= k;
        if (column > column_gain) column_gain = column;
    }
    // The band's own points (and its guards'), each at this frequency with the loop's
    // exact norm sqrt(lambda_max(G N)), N = M M^H: only those within the guard of the tone
    // itself are the designed loop. The exact value is below both bounds at its point, so
    // it enters both maxima (switched error keeps the bounds).
    const float det_n = n11 * n22 - (n12_re * n12_re + n12_im * n12_im);
    for (int32_t i = near_first_[b]; i < near_end_[b]; ++i) {
        const float* g = point_gram_[i];
        if (fabsf(path_.frequency_hz(i) - h.f_hz) < loop_guard_hz_ || !(g[0] + g[1] > 0.0f)) continue;
        const float k_i = update_gain(point_s_[i], point_c_[i], s0, c0);
        if (one_at_a_time) {
            // The two bounds, as for the far points: no exact norm for a loop that switches.
            const float product = sqrtf(g[0]) * m * k_i;
            if (product > product_gain) product_gain = product;
            float column = 0.0f;
            for (int a = 0; a < na; ++a) column += row[a] * g[2 + a];
            column *= k_i;
            if (column > column_gain) column_gain = column;
            continue;
        }
        // tr(G N) = g11 n11 + g22 n22 + 2 Re(g12 conj(N12)), N12 = conj(n12) (gradient_gram);
        // det(G N) = det G det N.
        const float tr = g[0] * n11 + g[1] * n22 + 2.0f * (g[2] * n12_re - g[3] * n12_im);
        const float det = (g[0] * g[1] - (g[2] * g[2] + g[3] * g[3])) * det_n;
        const float half = 0.5f * tr;
        const float disc = half * half - det;
        const float lambda = half + sqrtf(disc > 0.0f ? disc : 0.0f);
        const float exact = sqrtf(lambda > 0.0f ? lambda : 0.0f) * k_i;
        if (exact > product_gain) product_gain = exact;
        if (exact > column_gain) column_gain = exact;
    }
    const float gain = 0.5f * (column_gain < product_gain ? column_gain : product_gain);
    if (!(gain > kMaxLoopGain)) return;
    const float scale = kMaxLoopGain / gain;
    h.step_limit = scale;
    h.mu *= scale;
    for (int j = 0; j < h.n_channels; ++j) {
        for (int a = 0; a < na; ++a) {
            h.kc[j][a] *= scale;
            h.ks[j][a] *= scale;
        }
    }
}

// Multiplications of the algorithm proper per sample (error mixing, filtered reference
// and gradient, update, output), counted from the loops in step(); supervision (levels,
// guard, amplitude limit) is not included.
void Controller::update_multiplications() {
    const int na = cfg_.n_actuators;
    const int leak = cfg_.leakage > 0.0f ? 2 : 0;
    // Per harmonic: the error channels the gradient reads, and what forms them.
    int channels = 1;
    int forming = 0;
    int shared = 0;
    switch (cfg_.algorithm) {
        case AVC_ALGO_SISO:
        case AVC_ALGO_SWITCHED:
            break;
        case AVC_ALGO_SIMO: {
            channels = 0;
            const uint32_t mask = objective_mask();
            for (int s = 0; s < cfg_.n_sensors; ++s) channels += (mask & bit(s)) ? 1 : 0;
            break;
        }
        case AVC_ALGO_MIXED:
            channels = cfg_.mix_group_count;
            for (int g = 0; g < cfg_.mix_group_count; ++g) {
                for (int s = 0; s < cfg_.n_sensors; ++s) {
                    forming += ((cfg_.mix_group_mask[g] & ~failed_) & bit(s)) ? 1 : 0;
                }
            }
            break;
        case AVC_ALGO_PROJECTED:
            // y_p: 4 na + 2; tracker 4; T D 4; y_v 4 na; prediction 2.
            forming = 4 * na + 2 + 4 + 4 + 4 * na + 2;
            shared = 2;  // 2 alpha d_p, output gain on y_p
            break;
        default:
            multiplications_ = 0;
            return;
    }
    const int block = cfg_.update_block;
    int per_harmonic = 0;
    if (block <= 1) {
        // Gradient 2 per channel and actuator, its rotation 4, leakage, output 2.
        per_harmonic = forming + na * (2 * channels + 4 + leak + 2);
    } else {
        // Demodulation 2 per channel and output 2 per actuator every sample; the block's
        // complex products (4 per channel and actuator) and leakage once per block.
        per_harmonic = forming + 2 * channels + 2 * na + (na * (4 * channels + leak) + block - 1) / block;
    }
    multiplications_ = shared + per_harmonic * cfg_.n_harmonics;
    // Tracking: the lock-in per sample (dither on the output is additions only), and the
    // block's Kalman steps spread over the block.
    if (tracking()) multiplications_ += path_tracker_.multiplications_per_sample(cfg_.n_harmonics);
    if (cfg_.step_size == AVC_STEP_SIZE_VARIABLE) {
        multiplications_ += (variable_step_.multiplications_per_sample(cfg_.n_harmonics) + block - 1) / block;
    }
}

// The sensors whose paths tracking estimates: those the update reads (the measured one
// for projected error; the virtual sensor's path follows it).
uint32_t Controller::tracked_sensors() const {
    if (cfg_.algorithm == AVC_ALGO_PROJECTED) return bit(cfg_.projected_measured) & usable_mask_;
    return objective_mask_;
}

void Controller::fail_sensor(int s) {
    failed_ |= bit(s);
    faults_ |= AVC_FAULT_SENSOR_FAILED;
    stuck_count_[s] = 0;
    stuck_mask_ &= ~bit(s);
    refresh_all();
    if (tracking()) path_tracker_.set_tracked(tracked_sensors());
    if (!has_error_signal()) begin_fade(AVC_FAULT_NO_ERROR_SENSOR);
}

void Controller::mark_guard_reference() {
    guard_ref_active_ = 0;
    for (int n = 0; n < cfg_.n_harmonics; ++n) {
        guard_ref_hz_[n] = harmonic_[n].f_hz;
        if (harmonic_[n].active) guard_ref_active_ |= bit(n);
    }
    guard_retake_ = false;
}

void Controller::begin_fade(uint32_t fault) {
    faults_ |= fault;
    if (state_ == AVC_STATE_RUNNING) {
        state_ = AVC_STATE_FADING;
    } else if (state_ == AVC_STATE_ARMING) {
        state_ = AVC_STATE_FAULTED;
        output_gain_ = 0.0f;
        reset_coefficients();
    }
}

void Controller::switch_sensor() {
    const int count = cfg_.switch_count;
    flush_blocks();
    // Re-form the total from the sets at every switch so float rounding cannot drift.
    for (int a = 0; a < cfg_.n_actuators; ++a) {
        for (int n = 0; n < cfg_.n_harmonics; ++n) {
            float c = 0.0f;
            float s = 0.0f;
            for (int q = 0; q < count; ++q) {
                c += set_wc_[q][a][n];
                s += set_ws_[q][a][n];
            }
            wc_[a][n] = c;
            ws_[a][n] = s;
        }
    }
    for (int k = 1; k <= count; ++k) {
        const int q = (switch_position_ + k) % count;
        if (sensor_usable(cfg_.switch_order[q])) {
            switch_position_ = q;
            break;
        }
    }
    switch_count_down_ = switch_samples_;
}

float Controller::predict_virtual(const float* e, const float* c, const float* s) {
    const int p = cfg_.projected_measured;
    const int v = cfg_.projected_virtual;
    const int na = cfg_.n_actuators;
    // Modelled actuator part at p and v per harmonic: Y = sum_a H W, W = Uc - j Us.
    float ypr[AVC_MAX_HARMONICS], ypi[AVC_MAX_HARMONICS];
    float yvr[AVC_MAX_HARMONICS], yvi[AVC_MAX_HARMONICS];
    float y_p = 0.0f;
    for (int n = 0; n < cfg_.n_harmonics; ++n) {
        const Harmonic& h = harmonic_[n];
        ypr[n] = ypi[n] = yvr[n] = yvi[n] = 0.0f;
        if (!h.active) continue;
        for (int a = 0; a < na; ++a) {
            const float wc = wc_[a][n];
            const float ws = ws_[a][n];
            ypr[n] += h.hc[p][a] * wc + h.hs[p][a] * ws;
            ypi[n] += h.hs[p][a] * wc - h.hc[p][a] * ws;
            yvr[n] += h.hc[v][a] * wc + h.hs[v][a] * ws;
            yvi[n] += h.hs[v][a] * wc - h.hc[v][a] * ws;
        }
        y_p += ypr[n] * c[n] - ypi[n] * s[n];
    }
    // The primary part at p is what the modelled actuator part does not explain.
    const float d_p = e[p] - output_gain_ * y_p;
    const float beta = 2.0f * tracker_alpha_ * d_p;
    float e_v = 0.0f;
    for (int n = 0; n < cfg_.n_harmonics; ++n) {
        Harmonic& h = harmonic_[n];
        if (!h.active) continue;
        // D = 2 <d_p e^{-j theta}> by a one-pole average.
        h.dc += beta * c[n] - tracker_alpha_ * h.dc;
        h.di -= beta * s[n] + tracker_alpha_ * h.di;
        // Predicted e_v phasor: T_vp D + Y_v.
        const float pr = h.tc * h.dc - h.ts * h.di + yvr[n];
        const float pi = h.tc * h.di + h.ts * h.dc + yvi[n];
        e_v += pr * c[n] - pi * s[n];
    }
    return e_v;
}

// The error channels of a mixed or projected harmonic: each mixed group's sum, or the
// virtual sensor. Returns their number.
int Controller::channel_errors(const Harmonic& h, const float* e, float ev, float* eps) const {
    if (cfg_.algorithm == AVC_ALGO_MIXED) {
        for (int g = 0; g < h.n_channels; ++g) {
            float m = 0.0f;
            for (int k = 0; k < mix_size_[g]; ++k) {
                const int s_k = mix_members_[g][k];
                m += h.mix[g][s_k] * e[s_k];
            }
            eps[g] = m;
        }
        return h.n_channels;
    }
    eps[0] = ev;  // projected: the virtual sensor
    return 1;
}

bool Controller::adapt(const float* e, const float* c, const float* s, float ev) {
    if (cfg_.update_block > 1) return adapt_block(e, c, s, ev);
    const int na = cfg_.n_actuators;
    const bool leaky = cfg_.leakage > 0.0f;
    for (int n = 0; n < cfg_.n_harmonics; ++n) {
        const Harmonic& h = harmonic_[n];
        if (!h.active || h.n_channels == 0) continue;
        const float cn = c[n];
        const float sn = s[n];
        if (cfg_.algorithm == AVC_ALGO_SWITCHED) {
            const int q = switch_position_;
            const float x = e[h.channel_sensor[q]];
            float dc[AVC_MAX_ACTUATORS], ds[AVC_MAX_ACTUATORS];
            for (int a = 0; a < na; ++a) {
                const float ec = x * h.kc[q][a];
                const float es = x * h.ks[q][a];
                dc[a] = ec * cn - es * sn;
                ds[a] = es * cn + ec * sn;
            }
            const float v = variable_ ? variable_step_.scale(n, dc, ds) : 1.0f;
            move_coefficients(n, leaky ? h.leak : 1.0f, v, dc, ds);
            continue;
        }
        // The gradient of this harmonic, both actuators in one pass over its channels
        // (kc, ks hold zeros past n_actuators): E_a = sum_j eps_j K_ja.
        float ec[AVC_MAX_ACTUATORS] = {0.0f, 0.0f};
        float es[AVC_MAX_ACTUATORS] = {0.0f, 0.0f};
        const int channels = h.n_channels;
        if (cfg_.algorithm == AVC_ALGO_SISO || cfg_.algorithm == AVC_ALGO_SIMO) {
            // Channel j reads its sensor directly: no gathered copy.
            for (int j = 0; j < channels; ++j) {
                const float x = e[h.channel_sensor[j]];
                ec[0] += x * h.kc[j][0];
                es[0] += x * h.ks[j][0];
                ec[1] += x * h.kc[j][1];
                es[1] += x * h.ks[j][1];
            }
        } else {
            float eps[AVC_MAX_SENSORS];
            channel_errors(h, e, ev, eps);
            for (int j = 0; j < channels; ++j) {
                ec[0] += eps[j] * h.kc[j][0];
                es[0] += eps[j] * h.ks[j][0];
                ec[1] += eps[j] * h.kc[j][1];
                es[1] += eps[j] * h.ks[j][1];
            }
        }
        float dc[AVC_MAX_ACTUATORS], ds[AVC_MAX_ACTUATORS];
        for (int a = 0; a < na; ++a) {
            dc[a] = ec[a] * cn - es[a] * sn;
            ds[a] = es[a] * cn + ec[a] * sn;
        }
        // The variable step scales the whole harmonic's update by one share. (Written out,
        // not move_coefficients(): without leakage the per-sample loop skips its products.)
        const float v = variable_ ? variable_step_.scale(n, dc, ds) : 1.0f;
        for (int a = 0; a < na; ++a) {
            float& wc = wc_[a][n];
            float& ws = ws_[a][n];
            if (leaky) {
                wc *= h.leak;
                ws *= h.leak;
            }
            wc -= v * dc[a];
            ws -= v * ds[a];
        }
    }
    return true;
}

// Block adaptation: every sample, each error channel demodulated at each harmonic and
// summed; harmonic n's sum applied at position n mod update_block of the block. The
// gains K are constant between updates, so sum_t Re(sum_j eps_j(t) K_j e^{j theta(t)})
// = Re(sum_j K_j sum_t eps_j(t) e^{j theta(t)}): the update is the sum of the per-sample
// ones the block holds, applied at once (docs/CONTROL.md section 5). Projected error is
// the exception to "exactly": its virtual error depends on the coefficients, which now
// change once per block.
bool Controller::adapt_block(const float* e, const float* c, const float* s, float ev) {
    bool updated = false;
    const int32_t block = cfg_.update_block;
    const int nh = cfg_.n_harmonics;
    if (cfg_.algorithm == AVC_ALGO_SISO || cfg_.algorithm == AVC_ALGO_SIMO) {
        // The same sensors for every harmonic. The phasors are zero for a harmonic that is
        // off; one that is on without an error channel (its sensors failed) gets zeros too.
        const float* zc = c;
        const float* zs = s;
        float zc_on[AVC_MAX_HARMONICS], zs_on[AVC_MAX_HARMONICS];
        if (adapting_mask_ != active_mask_) {
            for (int n = 0; n < nh; ++n) {
                const bool on = (adapting_mask_ & bit(n)) != 0u;
                zc_on[n] = on ? c[n] : 0.0f;
                zs_on[n] = on ? s[n] : 0.0f;
            }
            zc = zc_on;
            zs = zs_on;
        }
        demodulate(nh, e, demod_sensor_, n_demod_, zc, zs, demod_);
    } else {
        for (int n = 0; n < nh; ++n) {
            Harmonic& h = harmonic_[n];
            if (!h.active || h.n_channels == 0) continue;
            const float cn = c[n];
            const float sn = s[n];
            if (cfg_.algorithm == AVC_ALGO_SWITCHED) {
                const int q = switch_position_;
                const float x = e[h.channel_sensor[q]];
                h.block_cs[q][0] += x * cn;
                h.block_cs[q][1] += x * sn;
            } else {
                float eps[AVC_MAX_SENSORS];
                const int channels = channel_errors(h, e, ev, eps);
                for (int j = 0; j < channels; ++j) {
                    h.block_cs[j][0] += eps[j] * cn;
                    h.block_cs[j][1] += eps[j] * sn;
                }
            }
        }
    }
    ++adapted_samples_;
    // Harmonic n's update at position n mod update_block: spread over the block.
    for (int n = block_position_; n < nh; n += block) {
        if (!(adapting_mask_ & bit(n))) continue;
        apply_block(n);
        updated = true;
    }
    if (++block_position_ >= block) block_position_ = 0;
    return updated;
}

// The summed update of the k samples harmonic n gathered since its last one: the
// per-sample dc, ds summed over them, and the leakage of k samples, leak^k.
void Controller::apply_block(int n) {
    Harmonic& h = harmonic_[n];
    const bool switched = cfg_.algorithm == AVC_ALGO_SWITCHED;
    const bool by_sensor = cfg_.algorithm == AVC_ALGO_SISO || cfg_.algorithm == AVC_ALGO_SIMO;
    const int first = switched ? switch_position_ : 0;
    const int last = switched ? switch_position_ + 1 : h.n_channels;
    // kc, ks hold zeros past n_actuators: both actuators in one pass.
    float dc0 = 0.0f, ds0 = 0.0f, dc1 = 0.0f, ds1 = 0.0f;
    for (int j = first; j < last; ++j) {
        const float* sum = by_sensor ? demod_[n][demod_slot_[h.channel_sensor[j]]] : h.block_cs[j];
        const float bc = sum[0];
        const float bs = sum[1];
        const float* kc = h.kc[j];
        const float* ks = h.ks[j];
        dc0 += kc[0] * bc - ks[0] * bs;
        ds0 += ks[0] * bc + kc[0] * bs;
        dc1 += kc[1] * bc - ks[1] * bs;
        ds1 += ks[1] * bc + kc[1] * bs;
    }
    float dc[AVC_MAX_ACTUATORS] = {dc0, dc1};
    float ds[AVC_MAX_ACTUATORS] = {ds0, ds1};
    const uint32_t pending = adapted_samples_ - gathered_from_[n];
    gathered_from_[n] = adapted_samples_;
    if (by_sensor) {
        for (int k = 0; k < n_demod_; ++k) demod_[n][k][0] = demod_[n][k][1] = 0.0f;
    } else {
        for (int j = first; j < last; ++j) h.block_cs[j][0] = h.block_cs[j][1] = 0.0f;
    }
    const float v = variable_ ? variable_step_.scale(n, dc, ds) : 1.0f;
    // A whole block's leakage precomputed; a shorter one (the first, or a flush) is rare.
    float leak = 1.0f;
    if (cfg_.leakage > 0.0f) {
        leak = pending == static_cast<uint32_t>(cfg_.update_block) ? h.leak_block
                                                                   : powf(h.leak, static_cast<float>(pending));
    }
    move_coefficients(n, leak, v, dc, ds);
}

// W <- leak W - v (dc + j ds) for harmonic n, per sample or per block. Switched error moves
// the set of its current sensor and keeps the total (wc_, ws_) the sum of the sets.
// Inlined: switched error calls it per sample.
__attribute__((always_inline)) inline void Controller::move_coefficients(int n, float leak, float v, const float* dc, const float* ds) {
    const int na = cfg_.n_actuators;
    if (cfg_.algorithm == AVC_ALGO_SWITCHED) {
        const int q = switch_position_;
        for (int a = 0; a < na; ++a) {
            const float old_c = set_wc_[q][a][n];
            const float old_s = set_ws_[q][a][n];
            const float new_c = leak * old_c - v * dc[a];
            const float new_s = leak * old_s - v * ds[a];
            set_wc_[q][a][n] = new_c;
            set_ws_[q][a][n] = new_s;
            wc_[a][n] += new_c - old_c;
            ws_[a][n] += new_s - old_s;
        }
        return;
    }
    for (int a = 0; a < na; ++a) {
        wc_[a][n] = leak * wc_[a][n] - v * dc[a];
        ws_[a][n] = leak * ws_[a][n] - v * ds[a];
    }
}

// SISO/SIMO block adaptation demodulates each usable sensor of the objective once per
// harmonic; every harmonic's channels are among them.
void Controller::update_demodulation() {
    n_demod_ = 0;
    const uint32_t mask = objective_mask_ & usable_mask_;
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) {
        demod_slot_[s] = -1;
        if (s < cfg_.n_sensors && (mask & bit(s))) {
            demod_slot_[s] = n_demod_;
            demod_sensor_[n_demod_++] = s;
        }
    }
}

// Before harmonic n's gains change (a new operating point, a tracked path, a failed
// sensor) or the switched sensor moves on: its pending samples update with the gains they
// were gathered under. Outside a run they are dropped.
void Controller::flush_block(int n) {
    if (flush_pending(n)) limit_amplitude();
}

// Every harmonic's, then one amplitude limit.
void Controller::flush_blocks() {
    bool applied = false;
    for (int n = 0; n < cfg_.n_harmonics; ++n) applied = flush_pending(n) || applied;
    if (applied) limit_amplitude();
}

bool Controller::flush_pending(int n) {
    Harmonic& h = harmonic_[n];
    if (adapted_samples_ == gathered_from_[n]) return false;
    if (state_ == AVC_STATE_RUNNING && h.active && h.n_channels > 0) {
        apply_block(n);
        return true;
    }
    clear_block(n);
    return false;
}

void Controller::clear_block(int n) {
    Harmonic& h = harmonic_[n];
    for (int k = 0; k < AVC_MAX_SENSORS; ++k) {
        h.block_cs[k][0] = h.block_cs[k][1] = 0.0f;
        demod_[n][k][0] = demod_[n][k][1] = 0.0f;
    }
    gathered_from_[n] = adapted_samples_;
}

// Which harmonics adapt: active and with an error channel (after any change of either).
void Controller::note_adapting() {
    adapting_mask_ = 0;
    active_mask_ = 0;
    for (int n = 0; n < cfg_.n_harmonics; ++n) {
        if (harmonic_[n].active) active_mask_ |= bit(n);
        if (harmonic_[n].active && harmonic_[n].n_channels > 0) adapting_mask_ |= bit(n);
    }
}

// Keep sum_n |W_an| within the output range: the drive then never clips, and the
// coefficients cannot wind up past the limit (a projection onto the feasible set).
void Controller::limit_amplitude() {
    saturated_ = 0;
    int active = 0;
    for (int n = 0; n < cfg_.n_harmonics; ++n) active += harmonic_[n].active ? 1 : 0;
    if (active == 0) return;
    const float peak2 = u_peak_ * u_peak_;
    for (int a = 0; a < cfg_.n_actuators; ++a) {
        float sum_sq = 0.0f;
        for (int n = 0; n < cfg_.n_harmonics; ++n) {
            sum_sq += wc_[a][n] * wc_[a][n] + ws_[a][n] * ws_[a][n];
        }
        // Cauchy-Schwarz: sum |W| <= sqrt(active * sum |W|^2); skip the roots when safe.
        if (static_cast<float>(active) * sum_sq <= peak2) continue;
        float sum_abs = 0.0f;
        for (int n = 0; n < cfg_.n_harmonics; ++n) {
            sum_abs += sqrtf(wc_[a][n] * wc_[a][n] + ws_[a][n] * ws_[a][n]);
        }
        if (!(sum_abs > u_peak_)) continue;
        const float scale = u_peak_ / sum_abs;
        for (int n = 0; n < cfg_.n_harmonics; ++n) {
            wc_[a][n] *= scale;
            ws_[a][n] *= scale;
            if (cfg_.algorithm == AVC_ALGO_SWITCHED) {
                for (int q = 0; q < cfg_.switch_count; ++q) {
                    set_wc_[q][a][n] *= scale;
                    set_ws_[q][a][n] *= scale;
                }
            }
        }
        saturated_ |= bit(a);
    }
}

void Controller::update_levels(const float* e, float ev) {
    const int ns = cfg_.n_sensors;
    const bool projected = cfg_.algorithm == AVC_ALGO_PROJECTED;
    if (state_ == AVC_STATE_ARMING) {
        // The level before control: a plain mean over the arming window.
        const uint32_t settle = arming_settle_;
        ++arming_count_;
        if (arming_count_ > settle) {
            for (int s = 0; s < ns; ++s) arming_sum_[s] += e[s] * e[s];
            arming_virtual_sum_ += ev * ev;
        }
        if (arming_count_ >= arming_samples_) {
            const float count = static_cast<float>(arming_samples_ - settle);
            for (int s = 0; s < ns; ++s) {
                level_[s] = arming_sum_[s] / count;
                level_before_[s] = level_[s];
            }
            virtual_level_ = arming_virtual_sum_ / count;
            virtual_level_before_ = virtual_level_;
            state_ = AVC_STATE_RUNNING;
            output_gain_ = 1.0f;
            over_count_ = 0;
            guard_phase_ = 0;
            mark_guard_reference();
        }
        return;
    }
    {
        // Restrict in this block only (no other access to level_ in it): the loop need not
        // reload for the inputs, and the guard below reads level_ after the block ends.
        const float alpha = level_alpha_;
        float* __restrict level = level_;
        for (int s = 0; s < ns; ++s) level[s] += alpha * (e[s] * e[s] - level[s]);
    }
    if (projected) virtual_level_ += level_alpha_ * (ev * ev - virtual_level_);
    if (state_ != AVC_STATE_RUNNING) return;
    // With block adaptation the guard looks once per block (guard_time_s still counts in
    // samples): a divergence is seen at most update_block samples later.
    const uint32_t look_samples = static_cast<uint32_t>(cfg_.update_block);
    if (look_samples > 1u) {
        if (++guard_phase_ < look_samples) return;
        guard_phase_ = 0;
    }
    // With no harmonic active the drive is zero and nothing can diverge: the reference
    // follows the level until control has something to do. When the operating point
    // moves, the reference may only rise (a run-up raises the uncontrolled level; a
    // step must not trade the uncontrolled reference for a momentarily controlled one).
    if (guard_ref_active_ == 0 || guard_retake_) {
        const bool follow = guard_ref_active_ == 0;
        for (int s = 0; s < ns; ++s) {
            level_before_[s] = follow || level_[s] > level_before_[s] ? level_[s] : level_before_[s];
        }
        if (follow || virtual_level_ > virtual_level_before_) virtual_level_before_ = virtual_level_;
        over_count_ = 0;
        mark_guard_reference();
    }

    const float floor_level = cfg_.sensor_lsb_v * cfg_.sensor_lsb_v;
    const uint32_t mask = objective_mask();
    bool over = false;
    if (cfg_.guard_mode == AVC_GUARD_ANY_SENSOR) {
        for (int s = 0; s < ns; ++s) {
            if (!(mask & bit(s))) continue;
            const float before = level_before_[s] > floor_level ? level_before_[s] : floor_level;
            over = over || level_[s] > guard_factor_ * before;
        }
    } else {
        float now = 0.0f;
        float before = 0.0f;
        for (int s = 0; s < ns; ++s) {
            if (!(mask & bit(s))) continue;
            now += level_[s];
            before += level_before_[s];
        }
        if (before < floor_level) before = floor_level;
        over = now > guard_factor_ * before && mask != 0;
    }
    if (projected) {
        const float before =
            virtual_level_before_ > floor_level ? virtual_level_before_ : floor_level;
        over = over || virtual_level_ > guard_factor_ * before;
    }
    if (over) {
        over_count_ += look_samples;
        if (over_count_ >= guard_samples_) begin_fade(AVC_FAULT_DIVERGENCE);
    } else {
        over_count_ = 0;
    }
}

void Controller::step(const float* e, float* u, uint16_t* dac) {
    if (!configured_) return;
    const int ns = cfg_.n_sensors;
    const int na = cfg_.n_actuators;
    const int nh = cfg_.n_harmonics;
    ++samples_;

    // One pass over the inputs: a NaN or Inf sample is a fault and never reaches the
    // state; a sensor at a rail for longer than stuck_time_s is dropped; dropped
    // sensors read as zero.
    const float rail_lo = cfg_.sensor_rail_low_v + cfg_.sensor_lsb_v;
    const float rail_hi = cfg_.sensor_rail_high_v - cfg_.sensor_lsb_v;
    float x[AVC_MAX_SENSORS];
    bool inputs_finite = true;
    // The common case in one tight pass: every sample copied, the ones not strictly inside
    // the rails (NaN included) marked and handled after.
    uint32_t outside = 0;
    for (int s = 0; s < ns; ++s) {
        const float v = e[s];
        x[s] = v;
        if (!(v > rail_lo && v < rail_hi)) outside |= bit(s);
    }
    // Back inside the rails: the stuck count starts again.
    if (stuck_mask_ & ~outside) {
        for (int s = 0; s < ns; ++s) {
            if ((stuck_mask_ & ~outside) & bit(s)) stuck_count_[s] = 0;
        }
        stuck_mask_ &= outside;
    }
    for (int s = 0; outside != 0u && s < ns; ++s) {
        if (!(outside & bit(s))) continue;
        float w = x[s];
        if (!finite(w)) {
            inputs_finite = false;
            w = 0.0f;
        }
        if (usable_mask_ & bit(s)) {
            if (w <= rail_lo || w >= rail_hi) {
                stuck_mask_ |= bit(s);
                if (++stuck_count_[s] >= stuck_samples_) fail_sensor(s);
            } else {
                stuck_count_[s] = 0;
                stuck_mask_ &= ~bit(s);
            }
        }
        x[s] = w;
    }
    // Failed sensors read as zero (a rare case: one pass over the mask).
    if (failed_ != 0) {
        for (int s = 0; s < ns; ++s) {
            if (failed_ & bit(s)) x[s] = 0.0f;
        }
    }
    if (!inputs_finite) begin_fade(AVC_FAULT_NOT_FINITE_INPUT);

    // cos, sin of each harmonic's phase (zero when it is off): from the accumulators every
    // kPhasorResync samples (and after a retune), by rotation in between.
    float* __restrict c = zc_;  // distinct from every other array here: this sample's phasors
    float* __restrict sn = zs_;
    if (phasor_countdown_ <= 0) {
        catch_up_phases();
        phasor_countdown_ = kPhasorResync;
        for (int n = 0; n < nh; ++n) {
            if (harmonic_[n].active) {
                cos_sin(harmonic_[n].phase.phase(), c[n], sn[n]);
            } else {
                c[n] = 0.0f;
                sn[n] = 0.0f;
            }
        }
    }

    float ev = 0.0f;
    if (cfg_.algorithm == AVC_ALGO_PROJECTED) ev = predict_virtual(x, c, sn);
    update_levels(x, ev);
    const bool dither = tracking() && state_ == AVC_STATE_RUNNING;
    const int tracked = path_tracker_.n_tracked();
    if (dither && tracked > 0 && tracking_next_ < nh * tracked) {
        // One (harmonic, sensor) filter of the finished block per sample; after a
        // harmonic's last sensor, its gains follow the new paths.
        const int n = tracking_next_ / tracked;
        const int k = tracking_next_ % tracked;
        ++tracking_next_;
        Harmonic& h = harmonic_[n];
        if (h.active) path_tracker_.update(n, k, h.hc, h.hs, fabsf(h.f_hz - h.correction_hz));
        if (k == tracked - 1 && path_tracker_.finish(n) && h.active) take_tracked_path(n);
    }
    // With tracking, adaptation waits for a first estimate: a table far off (150 degrees)
    // would otherwise drive the wrong way from the first sample.
    const bool warm = !tracking() || path_tracker_.blocks() >= kTrackingWarmupBlocks;
    if (state_ == AVC_STATE_RUNNING && inputs_finite && warm) {
        if (adapt(x, c, sn, ev)) limit_amplitude();
    }

    float out[AVC_MAX_ACTUATORS];
    bool state_finite = true;
    for (int a = 0; a < na; ++a) {
        float acc = 0.0f;
        if (dither) {
            for (int n = 0; n < nh; ++n) {
                acc += (wc_[a][n] + path_tracker_.dither_c(n, a)) * c[n] + (ws_[a][n] + path_tracker_.dither_s(n, a)) * sn[n];
            }
        } else {
            acc = synthesize(nh, wc_[a], ws_[a], c, sn);
        }
        if (output_gain_ != 1.0f) acc *= output_gain_;
        state_finite = state_finite && finite(acc);
        out[a] = acc;
    }
    if (!state_finite) {
        faults_ |= AVC_FAULT_NOT_FINITE_STATE;
        reset_coefficients();
        for (int n = 0; n < nh; ++n) {
            harmonic_[n].dc = 0.0f;
            harmonic_[n].di = 0.0f;
        }
        if (state_ != AVC_STATE_IDLE) state_ = AVC_STATE_FAULTED;
        output_gain_ = 0.0f;
        for (int a = 0; a < na; ++a) out[a] = 0.0f;
    }
    for (int a = 0; a < na; ++a) {
        float v = out[a];
        // Hard limits last, whatever happened above.
        if (v > u_high_) v = u_high_;
        if (v < u_low_) v = u_low_;
        if (u != nullptr) u[a] = v;
        if (dac != nullptr) {
            // v_dc + v >= v_min >= 0, so adding a half rounds to nearest.
            int32_t code = static_cast<int32_t>((cfg_.v_dc + v) * codes_per_volt_ + 0.5f);
            if (code < code_min_) code = code_min_;
            if (code > code_max_) code = code_max_;
            dac[a] = static_cast<uint16_t>(code);
        }
    }

    if (state_ == AVC_STATE_FADING) {
        output_gain_ -= fade_step_;
        if (output_gain_ <= 0.0f) {
            output_gain_ = 0.0f;
            reset_coefficients();
            state_ = AVC_STATE_FAULTED;
        }
    }
    if (dither && state_ == AVC_STATE_RUNNING && inputs_finite) {
        uint32_t active = 0;
        for (int n = 0; n < nh; ++n) active |= harmonic_[n].active ? bit(n) : 0u;
        const int only = cfg_.algorithm == AVC_ALGO_SWITCHED ? cfg_.switch_order[switch_position_] : -1;
        if (path_tracker_.accumulate(x, c, sn, wc_, ws_, active, only)) tracking_next_ = 0;
    }
    // The next sample's phasors: one complex product each (r to float precision, so the
    // rounding grows by about 1e-7 per sample for at most kPhasorResync samples).
    ++phase_lag_;
    --phasor_countdown_;
    for (int n = 0; n < nh; ++n) {
        const float zc = c[n] * rc_[n] - sn[n] * rs_[n];
        const float zs = c[n] * rs_[n] + sn[n] * rc_[n];
        c[n] = zc;
        sn[n] = zs;
    }
    if (cfg_.algorithm == AVC_ALGO_SWITCHED && state_ == AVC_STATE_RUNNING) {
        if (--switch_count_down_ == 0) switch_sensor();
    }
}

void Controller::coefficients(float* out) const {
    for (int a = 0; a < cfg_.n_actuators; ++a) {
        for (int n = 0; n < cfg_.n_harmonics; ++n) {
            out[(a * cfg_.n_harmonics + n) * 2 + 0] = wc_[a][n];
            out[(a * cfg_.n_harmonics + n) * 2 + 1] = ws_[a][n];
        }
    }
}

void Controller::status(avc_status_t* out) const {
    *out = avc_status_t{};
    out->state = state_;
    out->faults = faults_;
    out->failed_sensors = failed_;
    out->saturated = saturated_;
    out->samples = samples_;
    out->rpm = rpm_;
    out->gear = gear_;
    out->n_harmonics = configured_ ? cfg_.n_harmonics : 0;
    out->active_switch_sensor =
        cfg_.algorithm == AVC_ALGO_SWITCHED && configured_ ? cfg_.switch_order[switch_position_] : -1;
    for (int n = 0; n < cfg_.n_harmonics; ++n) {
        if (harmonic_[n].active) out->active_harmonics |= bit(n);
        out->frequencies_hz[n] = harmonic_[n].f_hz;
        out->mu[n] = harmonic_[n].mu;
        out->path_phase_error_deg[n] = harmonic_[n].phase_error_deg;
        out->step_scale[n] = variable_ ? variable_step_.last(n) : 1.0f;
    }
    out->tracking_blocks = configured_ && tracking() ? path_tracker_.blocks() : 0u;
    float now = 0.0f;
    float before = 0.0f;
    const uint32_t mask = objective_mask();
    for (int s = 0; s < cfg_.n_sensors; ++s) {
        out->sensor_level[s] = level_[s];
        if (mask & bit(s)) {
            now += level_[s];
            before += level_before_[s];
        }
    }
    if (cfg_.algorithm == AVC_ALGO_PROJECTED) {
        now = virtual_level_;
        before = virtual_level_before_;
    }
    out->objective_level = now;
    out->objective_level_before = before;
    out->output_gain = output_gain_;
}

}  // namespace avc
