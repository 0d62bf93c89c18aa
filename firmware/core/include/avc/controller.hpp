// Narrowband FxLMS controller family (docs/CONTROL.md): SISO, SIMO/MIMO, switched-error,
// mixed-error and projected-error, synchronous to the gear mesh harmonics.
//
// Fixed-size state, no heap, no exceptions. configure() runs in the main loop; step()
// runs once per sample in the sample interrupt; set_rpm() is cheap enough for either
// (interpolation of the tables at the new frequencies, no libm calls).
//
// Conventions: coefficients W_an = Uc - j Us so that u_a = sum_n Re(W_an e^{j theta_n})
// = Uc cos theta + Us sin theta. H_sa(f) maps that phasor to the sensor response phasor
// seen by the controller at the same sample (loop delay included in the phase).
#pragma once

#include <stdint.h>

#include "avc/config.h"
#include "avc/oscillator.hpp"
#include "avc/path_tracker.hpp"
#include "avc/variable_step.hpp"
#include "avc/transfer_table.hpp"

namespace avc {

// Defaults for every field; callers override what they need.
avc_config_t default_config();

// Full validation of a configuration with its tables; touches nothing but err.
int32_t validate(const avc_config_t& cfg, const avc_table_t* secondary_path,
                 const avc_table_t* transmissibility, avc_error_t* err);

enum TableKind { kSecondaryPath, kTransmissibility };
struct FrequencyRange {
    float lo;
    float hi;
};
// The parts of validate(): one table against its expected shape, and every setting
// given the frequency ranges the tables cover.
int32_t validate_table(const avc_table_t* table, int rows, int cols, TableKind kind,
                       avc_error_t* err);
int32_t validate_settings(const avc_config_t& cfg, FrequencyRange secondary_path,
                          FrequencyRange transmissibility, avc_error_t* err);

// The frequency harmonic n of a configuration has at an operating point: fixed_hz[n], or
// order x the teeth of its mesh in that gear x rpm / 60 (0 where the gear names no mesh).
float harmonic_frequency_hz(const avc_config_t& cfg, int n, float rpm, int32_t gear);

// A gearbox description on its own (n_gears 0: none): teeth in range for every gear.
int32_t validate_gearbox(const avc_gearbox_t& gearbox, avc_error_t* err);

const char* error_name(int32_t code);

// An error without a range (a missing table, a bad index, an unknown mode).
inline avc_error_t make_error(int32_t code, const char* field, int32_t index = -1) {
    return avc_error_t{code, index, field, 0, 0.0f, 0.0f};
}

class Controller {
public:
    // Leaves the controller unconfigured: step() then outputs V_DC's code of nothing
    // (zero drive) until configure() succeeds.
    void init();

    // Validates everything first; on any error returns its code and leaves the running
    // configuration, tables and state exactly as they were.
    int32_t configure(const avc_config_t& cfg, const avc_table_t* secondary_path,
                      const avc_table_t* transmissibility, avc_error_t* err);
    // Replaces the secondary path (same sizes), keeping the coefficients.
    int32_t set_secondary_path(const avc_table_t& secondary_path, avc_error_t* err);

    // The speed and the engaged gear the rpm-synchronous harmonics follow (gear 0: not
    // known; gear-mesh and final-drive harmonics are off then). set_rpm keeps the gear.
    void set_operating_point(float rpm, int32_t gear);
    void set_rpm(float rpm);
    float rpm() const { return rpm_; }
    int32_t gear() const { return gear_; }
    // The tracked frequency of each harmonic (0 where it has none: gear not known);
    // returns the number of harmonics.
    int32_t frequencies(float* hz) const;
    int32_t set_fixed_frequencies(const float* hz, int32_t count, avc_error_t* err);

    // enable: measure the level before control (arming), then adapt. disable: output
    // zero now, coefficients reset. clear_faults: forget latched faults and failed sensors.
    void enable();
    void disable();
    void clear_faults();
    // A fault found outside the core (a stalled bus): latched, and the output goes to
    // zero at once (no fade: the signal chain itself cannot be trusted).
    void raise_fault(uint32_t fault);
    // A fault outside the controller that asks for a fade (the speed source lost): running
    // control fades out over fade_time_s on its last frequencies, arming stops at once;
    // latched until cleared.
    void fade_out(uint32_t fault) { begin_fade(fault); }

    // One sample: e[n_sensors] sensor volts (bias removed) in; u[n_actuators] actuator
    // volts around v_dc and dac[n_actuators] codes out (either may be null).
    void step(const float* e, float* u, uint16_t* dac);

    // The share of the tau_s step harmonic n adapts with: 1, or less where the loop bound
    // had to cut it (a path far below the table's strongest, as at a run-up's low speeds).
    float step_limit(int n) const { return harmonic_[n].step_limit; }

    // [a][n][2] = (Uc, Us), switched sets summed.
    void coefficients(float* out) const;
    void status(avc_status_t* out) const;
    int32_t multiplications_per_sample() const { return multiplications_; }
    bool configured() const { return configured_; }
    int32_t state() const { return state_; }
    uint32_t faults() const { return faults_; }
    const avc_config_t& config() const { return cfg_; }

private:
    using PathTable = TransferTable<AVC_MAX_SENSORS, AVC_MAX_ACTUATORS>;
    using RatioTable = TransferTable<1, 1>;

    struct Harmonic {
        PhaseAccumulator phase;
        float f_hz;
        bool active;
        float mu;
        float step_limit;  // mu in use over the tau_s step: below 1 where the loop bound cut it
        float leak;   // 1 - mu * leakage
        float leak_block;  // leak^update_block: a whole block's leakage
        float hc[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS];  // H_sa(f_n)
        float hs[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS];
        // Gradient coefficients per error channel j and actuator, mu folded in:
        // SISO/SIMO: channel j = sensor channel_sensor[j]; switched: j = list position;
        // mixed: j = group; projected: j = 0 (the virtual sensor).
        int32_t n_channels;
        int32_t channel_sensor[AVC_MAX_SENSORS];
        float kc[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS];
        float ks[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS];
        float mix[AVC_MAX_MIX_GROUPS][AVC_MAX_SENSORS];  // sigma_s b_s per group
        float tc, ts;   // transmissibility T_vp(f_n)
        float dc, di;   // tracked primary phasor at the measured sensor
        // Path tracking: the table's value at f_n, and what tracking learned on top of it
        // (kept while the frequency moves less than kCorrectionSpan from correction_hz).
        float tab_c[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS];
        float tab_s[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS];
        float corr_c[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS];
        float corr_s[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS];
        float correction_hz;
        float phase_error_deg;
        // Block adaptation (update_block > 1), switched, mixed and projected: each error
        // channel demodulated at this harmonic and summed over the samples since its last
        // update, as (cos, sin) pairs. SISO/SIMO keep theirs in demod_.
        float block_cs[AVC_MAX_SENSORS][2];
    };

    void apply(const avc_config_t& cfg, const avc_table_t* secondary_path,
               const avc_table_t* transmissibility);
    void refresh_harmonic(int n);
    void derive_gains(int n);
    void load_path(Harmonic& h, int n, const GridPosition& at);
    void clear_corrections(Harmonic& h);
    void take_tracked_path(int n);
    bool tracking() const { return cfg_.path_tracking == AVC_TRACKING_ONLINE; }
    uint32_t tracked_sensors() const;
    void limit_step(Harmonic& h);
    // N = M M^H (na x na) of harmonic h's error-to-drive map M, as limit_step reads it
    // (every error but switched, whose loop switches and keeps the norm bounds).
    void gradient_gram(const Harmonic& h, float& n11, float& n22, float& n12_re, float& n12_im) const;
    void normalise_directions(Harmonic& h);
    void compute_loop_envelope();
    void retune_harmonic(int n);
    void note_operating_point(int n, float f, bool active);
    void refresh_all();
    void compute_weights(const Harmonic& h, float* b) const;
    void update_multiplications();
    void reset_coefficients();
    void clear_harmonic_coefficients(int n);
    void begin_fade(uint32_t fault);
    void mark_guard_reference();
    void fail_sensor(int s);
    uint32_t objective_mask() const;
    bool sensor_usable(int s) const;
    bool has_error_signal() const;
    void update_masks();

    // Returns true if any coefficient changed (the amplitude limit then runs).
    bool adapt(const float* e, const float* c, const float* s, float ev);
    bool adapt_block(const float* e, const float* c, const float* s, float ev);
    int channel_errors(const Harmonic& h, const float* e, float ev, float* eps) const;
    void apply_block(int n);
    void move_coefficients(int n, float leak, float v, const float* dc, const float* ds);
    void flush_block(int n);
    void flush_blocks();
    bool flush_pending(int n);  // true if it applied an update (the amplitude limit is due)
    void clear_block(int n);
    void limit_amplitude();
    float predict_virtual(const float* e, const float* c, const float* s);
    void update_levels(const float* e, float ev);
    void switch_sensor();

    avc_config_t cfg_{};
    bool configured_ = false;
    PathTable path_;
    RatioTable ratio_;
    Harmonic harmonic_[AVC_MAX_HARMONICS];

    float wc_[AVC_MAX_ACTUATORS][AVC_MAX_HARMONICS];
    float ws_[AVC_MAX_ACTUATORS][AVC_MAX_HARMONICS];
    // Switched: one set per list position; wc_/ws_ hold their sum.
    float set_wc_[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS][AVC_MAX_HARMONICS];
    float set_ws_[AVC_MAX_SENSORS][AVC_MAX_ACTUATORS][AVC_MAX_HARMONICS];

    float rpm_;
    int32_t gear_;
    uint32_t next_refresh_ = 0;  // the harmonic whose gains the next speed change refreshes
    int32_t state_;
    uint32_t faults_;
    uint32_t failed_;
    uint32_t saturated_;
    uint32_t usable_mask_ = 0;
    uint32_t objective_mask_ = 0;
    uint64_t samples_;
    int32_t multiplications_;

    // Out-of-band loop bound of the secondary-path table (docs/CONTROL.md section 5), per
    // band of harmonic frequencies, over the table's points f_i outside the band widened by
    // the adaptation's own bandwidth. The few points with the largest bound are kept whole
    // (their half-angle and path norms) and evaluated at the harmonic's own frequency; the
    // others are folded into an envelope at the band's worst edge: ||H(f_i)||_F k(f_i, f)
    // and, per actuator column, ||H(f_i) e_a|| k(f_i, f), k the narrowband update's gain
    // away from its tone. Computed when the table or tau changes. The points inside a
    // band (and within the guard of its edges) are kept one by one, with the first and
    // last of each band's: at the harmonic's own frequency only those within the guard of
    // the tone are the designed loop, and a lightly damped mode a band-width from the tone
    // (the coupled gearbox's at 535 Hz, 45 dB above its 2nd order at 440 Hz) is not. Each
    // keeps G = H^H H over the sensors read (na x na, Hermitian), so that the loop's norm
    // there is exact: ||H M||^2 = lambda_max(G M M^H); near the tone the norm bounds
    // (||H|| ||M||, per actuator) overstate it many times with the matrix step.
    static constexpr int kLoopBands = 64;
    static constexpr int kLoopCandidates = 4;
    struct LoopBand {
        int n_candidates;
        float candidate_s[kLoopCandidates];  // sin, cos of pi f_i / fs
        float candidate_c[kLoopCandidates];
        float candidate_norm[kLoopCandidates];  // ||H(f_i)|| over the sensors the update reads
        float candidate_column[kLoopCandidates][AVC_MAX_ACTUATORS];
        float candidate_score[kLoopCandidates];  // at the band's worst edge, for the ranking
        float rest_norm;  // envelope of the other points, k at the band's worst edge
        float rest_column[AVC_MAX_ACTUATORS];
    };
    LoopBand loop_band_[kLoopBands];
    float loop_band_lo_hz_ = 0.0f;
    float loop_band_width_hz_ = 0.0f;
    float loop_guard_hz_ = 0.0f;  // ten adaptation bandwidths: the designed loop
    int32_t near_first_[kLoopBands] = {};  // the table points of band b and its guards
    int32_t near_end_[kLoopBands] = {};
    float point_s_[AVC_MAX_TABLE_POINTS] = {};  // sin, cos of pi f_i / fs
    float point_c_[AVC_MAX_TABLE_POINTS] = {};
    // G's g11, g22, Re g12, Im g12 (switched error, which reads one sensor at a time:
    // the largest row's ||h||^2, unused, and each actuator's largest |h_sa|, for the
    // product and per-actuator bounds).
    float point_gram_[AVC_MAX_TABLE_POINTS][4] = {};

    // Output chain, derived at configure.
    float u_low_, u_high_, u_peak_;
    float codes_per_volt_;
    int32_t code_min_, code_max_, code_idle_;
    float output_gain_, fade_step_;

    // Levels and guard.
    float level_alpha_;
    float level_[AVC_MAX_SENSORS];
    float level_before_[AVC_MAX_SENSORS];
    float virtual_level_, virtual_level_before_;
    float arming_sum_[AVC_MAX_SENSORS];
    float arming_virtual_sum_;
    uint32_t arming_count_, arming_samples_, arming_settle_;
    uint32_t over_count_, guard_samples_;
    uint32_t guard_phase_ = 0;  // samples since the guard last looked (block adaptation)
    // Where the guard's reference level was taken: re-taken when the operating point moves.
    float guard_ref_hz_[AVC_MAX_HARMONICS];
    uint32_t guard_ref_active_;
    bool guard_retake_;
    float guard_factor_;
    uint32_t stuck_count_[AVC_MAX_SENSORS];
    uint32_t stuck_mask_ = 0;  // sensors whose stuck count is not zero
    uint32_t stuck_samples_;

    // Switched.
    int32_t switch_position_;
    uint32_t switch_count_down_, switch_samples_;

    // Mixed: usable members of each group.
    int32_t mix_members_[AVC_MAX_MIX_GROUPS][AVC_MAX_SENSORS];
    int32_t mix_size_[AVC_MAX_MIX_GROUPS];

    // Projected.
    float tracker_alpha_;

    // Online path tracking: the estimator, and the (harmonic, sensor) filter of a finished
    // block taken next (one per sample after a block ends, harmonic x sensors + sensor).
    PathTracker path_tracker_;
    int32_t tracking_next_ = 0;
    // Variable step size (step_size = variable).
    VariableStep variable_step_;
    bool variable_ = false;
    // Block adaptation: the position in the block; harmonic n updates at position n mod
    // update_block, so the updates of one block fall on different samples.
    int32_t block_position_ = 0;
    // Samples the block demodulation has taken, and that count when each harmonic's sums
    // last started: the difference is how many samples they hold (modulo 2^32).
    uint32_t adapted_samples_ = 0;
    uint32_t gathered_from_[AVC_MAX_HARMONICS] = {};
    uint32_t adapting_mask_ = 0;               // harmonics that adapt (active, with channels)
    uint32_t active_mask_ = 0;
    void note_adapting();
    // The reference phasors: cos, sin of each harmonic's phase by recursion, z <- z r with r
    // its per-sample rotation (zero for a harmonic that is off), taken again from the
    // 64-bit accumulators every kPhasorResync samples and after every retune. The
    // accumulators wait until then and advance by the samples they missed (exact: the
    // arithmetic is modulo 2^64). One complex product per harmonic and sample instead of
    // two table interpolations.
    static constexpr int32_t kPhasorResync = 32;
    int32_t phase_lag_ = 0;
    int32_t phasor_countdown_ = 0;  // samples until the phasors are taken from the accumulators
    float zc_[AVC_MAX_HARMONICS] = {};
    float zs_[AVC_MAX_HARMONICS] = {};
    float rc_[AVC_MAX_HARMONICS] = {};
    float rs_[AVC_MAX_HARMONICS] = {};
    void catch_up_phases();
    void tune(int n, float f_hz);
    // SISO/SIMO: the sensors demodulated for block adaptation (usable, in the objective),
    // once per sample for every harmonic; demod_slot_[s] is sensor s's place among them.
    int32_t demod_sensor_[AVC_MAX_SENSORS];
    int32_t demod_slot_[AVC_MAX_SENSORS];
    int32_t n_demod_ = 0;
    // Their sums per harmonic and slot, (cos, sin): an update reads its harmonic's row in
    // order, and a sample's demodulation reaches every row at fixed offsets.
    float demod_[AVC_MAX_HARMONICS][AVC_MAX_SENSORS][2];
    void update_demodulation();
};

}  // namespace avc
