// Configuration defaults and validation. Validation reads its inputs only, so a rejected
// configuration can never disturb the running one.
#include <math.h>

#include "avc/controller.hpp"

namespace avc {
namespace {

struct Reporter {
    avc_error_t* err;
    int32_t fail(int32_t code, const char* field, int32_t index = -1) const {
        if (err != nullptr) *err = avc_error_t{code, index, field, 0, 0.0f, 0.0f};
        return code;
    }
    // A value outside its physical range: the range goes with the error, so the host can
    // say what was expected.
    int32_t out_of_range(const char* field, float lo, float hi, int32_t index = -1) const {
        if (err != nullptr) *err = avc_error_t{AVC_ERR_RANGE, index, field, 1, lo, hi};
        return AVC_ERR_RANGE;
    }
};

bool finite(float x) { return isfinite(x) != 0; }

// A finite number within [lo, hi]; NaN/Inf is reported as such, not as a range error.
int32_t check_range(const Reporter& r, float x, float lo, float hi, const char* field,
                    int32_t index = -1) {
    if (!finite(x)) return r.fail(AVC_ERR_NOT_FINITE, field, index);
    if (x < lo || x > hi) return r.out_of_range(field, lo, hi, index);
    return AVC_OK;
}

// Physical ranges of the settings (units in the names). Wide enough for any bench this
// board can drive, narrow enough that a typo (3e38, a unit slip of 1000) is refused
// instead of being converted to something undefined.
constexpr float kMaxRpm = AVC_MAX_RPM;  // gearbox input speed
constexpr float kMaxTeeth = 1000.0f;
constexpr float kMaxOrder = 100.0f;
constexpr float kMaxSeconds = 3600.0f;       // any time constant or duration
constexpr float kMaxGuardSeconds = 60.0f;
constexpr float kMaxActuatorVolts = 1000.0f;
constexpr float kMaxSensorVolts = 100.0f;    // rails, bias removed (any conditioning output)
constexpr float kMaxMu = 1.0e6f;
constexpr float kMaxLeakage = 1.0e6f;
constexpr float kMaxWeight = 1.0e6f;
constexpr float kMaxMarginDb = 60.0f;

// The gearbox, when harmonics follow its meshes (needed) or when it is given (checked).
int32_t check_gearbox(const Reporter& r, const avc_gearbox_t& g, bool needed) {
    if (g.n_gears == 0 && !needed) return AVC_OK;
    if (g.n_gears < 1 || g.n_gears > AVC_MAX_GEARS) {
        return r.out_of_range("gearbox.n_gears", 1.0f, static_cast<float>(AVC_MAX_GEARS));
    }
    int32_t code = AVC_OK;
    for (int i = 0; i < g.n_gears; ++i) {
        if ((code = check_range(r, g.pinion_teeth[i], 1.0f, kMaxTeeth, "gearbox.pinion_teeth", i))) return code;
        if ((code = check_range(r, g.wheel_teeth[i], 1.0f, kMaxTeeth, "gearbox.wheel_teeth", i))) return code;
    }
    if ((code = check_range(r, g.final_pinion_teeth, 1.0f, kMaxTeeth, "gearbox.final_pinion_teeth"))) return code;
    return check_range(r, g.final_wheel_teeth, 1.0f, kMaxTeeth, "gearbox.final_wheel_teeth");
}

struct TableNames {
    const char* table;
    const char* n_points;
    const char* freqs;
    const char* values;
};

constexpr TableNames kPathNames{"secondary_path", "secondary_path.n_points",
                                "secondary_path.freqs_hz", "secondary_path.values"};
constexpr TableNames kRatioNames{"transmissibility", "transmissibility.n_points",
                                 "transmissibility.freqs_hz", "transmissibility.values"};

int32_t check_table(const Reporter& r, const avc_table_t* t, int rows, int cols,
                    const TableNames& names) {
    // Shapes come from an already size-checked configuration.
    if (t == nullptr) return r.fail(AVC_ERR_TABLE_MISSING, names.table);
    if (t->n_points < 2 || t->n_points > AVC_MAX_TABLE_POINTS) {
        return r.fail(AVC_ERR_SIZE, names.n_points);
    }
    if (t->freqs_hz == nullptr) return r.fail(AVC_ERR_NULL, names.freqs);
    if (t->re == nullptr || t->im == nullptr) return r.fail(AVC_ERR_NULL, names.values);
    for (int32_t i = 0; i < t->n_points; ++i) {
        const float f = t->freqs_hz[i];
        if (!finite(f)) return r.fail(AVC_ERR_NOT_FINITE, names.freqs, i);
        if (!(f > 0.0f)) return r.fail(AVC_ERR_RANGE, names.freqs, i);
        if (i > 0 && !(f > t->freqs_hz[i - 1])) return r.fail(AVC_ERR_TABLE_ORDER, names.freqs, i);
    }
    const int32_t n_values = t->n_points * rows * cols;
    for (int32_t k = 0; k < n_values; ++k) {
        if (!finite(t->re[k]) || !finite(t->im[k])) {
            return r.fail(AVC_ERR_NOT_FINITE, names.values, k);
        }
    }
    return AVC_OK;
}

int32_t check_sensor(const Reporter& r, int32_t s, int32_t n_sensors, const char* field,
                     int32_t index = -1) {
    if (s < 0 || s >= n_sensors) return r.fail(AVC_ERR_INDEX, field, index);
    return AVC_OK;
}

int32_t check_sizes(const Reporter& r, const avc_config_t& c) {
    int32_t code = AVC_OK;
    if ((code = check_range(r, c.fs_hz, 1000.0f, 200000.0f, "fs_hz"))) return code;
    if (c.n_sensors < 1 || c.n_sensors > AVC_MAX_SENSORS) return r.fail(AVC_ERR_SIZE, "n_sensors");
    if (c.n_actuators < 1 || c.n_actuators > AVC_MAX_ACTUATORS) {
        return r.fail(AVC_ERR_SIZE, "n_actuators");
    }
    if (c.n_harmonics < 1 || c.n_harmonics > AVC_MAX_HARMONICS) {
        return r.fail(AVC_ERR_SIZE, "n_harmonics");
    }
    if (c.algorithm < AVC_ALGO_SISO || c.algorithm > AVC_ALGO_PROJECTED) {
        return r.fail(AVC_ERR_UNKNOWN_MODE, "algorithm");
    }
    return AVC_OK;
}

}  // namespace

int32_t validate_table(const avc_table_t* table, int rows, int cols, TableKind kind,
                       avc_error_t* err) {
    const Reporter r{err};
    return check_table(r, table, rows, cols, kind == kSecondaryPath ? kPathNames : kRatioNames);
}

int32_t validate(const avc_config_t& c, const avc_table_t* path, const avc_table_t* ratio,
                 avc_error_t* err) {
    const Reporter r{err};
    int32_t code = AVC_OK;
    if ((code = check_sizes(r, c))) return code;
    if ((code = check_table(r, path, c.n_sensors, c.n_actuators, kPathNames))) return code;
    const FrequencyRange path_range{path->freqs_hz[0], path->freqs_hz[path->n_points - 1]};
    FrequencyRange ratio_range{0.0f, 0.0f};
    if (c.algorithm == AVC_ALGO_PROJECTED) {
        if ((code = check_table(r, ratio, 1, 1, kRatioNames))) return code;
        ratio_range = FrequencyRange{ratio->freqs_hz[0], ratio->freqs_hz[ratio->n_points - 1]};
    }
    return validate_settings(c, path_range, ratio_range, err);
}

int32_t validate_gearbox(const avc_gearbox_t& gearbox, avc_error_t* err) {
    const Reporter r{err};
    return check_gearbox(r, gearbox, false);
}

avc_config_t default_config() {
    avc_config_t c{};
    c.fs_hz = 20000.0f;
    c.n_sensors = 1;
    c.n_actuators = 1;
    c.n_harmonics = 1;
    c.algorithm = AVC_ALGO_SISO;
    c.reference_mode = AVC_REF_FIXED;
    c.teeth = 12.0f;
    for (int n = 0; n < AVC_MAX_HARMONICS; ++n) {
        c.orders[n] = static_cast<float>(n + 1);
        c.fixed_hz[n] = 2500.0f;
    }
    c.initial_rpm = 0.0f;
    c.initial_gear = 0;
    for (int n = 0; n < AVC_MAX_HARMONICS; ++n) c.mesh[n] = AVC_MESH_TEETH;
    c.gearbox = avc_gearbox_t{};
    c.mu = 0.0f;
    c.tau_s = 0.1f;
    c.leakage = 0.0f;
    c.weight_mode = AVC_WEIGHTS_EQUAL;
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) {
        c.weights[s] = 1.0f;
        c.switch_order[s] = s;
    }
    c.siso_sensor = 0;
    c.switch_count = 0;  // 0: every sensor in index order
    c.switch_period_s = 0.001f;
    c.mix_group_count = 0;  // 0: one group of every sensor, referenced to sensor 0
    c.mix_sign_mode = AVC_MIX_SIGNS_AUTO;
    for (int g = 0; g < AVC_MAX_MIX_GROUPS; ++g) {
        c.mix_group_mask[g] = 0;
        c.mix_reference[g] = 0;
        for (int s = 0; s < AVC_MAX_SENSORS; ++s) c.mix_signs[g][s] = 1.0f;
    }
    c.projected_measured = 0;
    c.projected_virtual = 1;
    c.projected_average_s = 0.01f;
    c.v_dc = 60.0f;
    c.v_min = 0.0f;
    c.v_max = 120.0f;
    c.amp_gain = 45.0f;
    c.dac_vref = 3.3f;
    c.sensor_rail_low_v = -1.65f;
    c.sensor_rail_high_v = 0.85f;
    c.sensor_lsb_v = 2.5f / 4096.0f;
    c.stuck_time_s = 0.02f;
    c.guard_mode = AVC_GUARD_OBJECTIVE_SUM;
    c.guard_margin_db = 6.0f;
    c.guard_time_s = 0.2f;
    c.fade_time_s = 0.05f;
    c.level_average_s = 0.02f;
    c.guard_retake_fraction = 0.005f;
    c.step_normalisation = AVC_STEP_MATRIX;
    c.path_tracking = AVC_TRACKING_OFF;
    c.tracking_dither_v = 0.05f;
    c.tracking_block_s = 0.1f;
    c.tracking_memory_s = 1.0f;
    c.step_size = AVC_STEP_SIZE_FIXED;
    c.step_size_floor = 0.05f;
    c.update_block = 1;
    return c;
}

int32_t validate_settings(const avc_config_t& c, FrequencyRange path_range,
                          FrequencyRange ratio_range, avc_error_t* err) {
    const Reporter r{err};
    int32_t code = AVC_OK;
    if ((code = check_sizes(r, c))) return code;
    const float fs = c.fs_hz;
    const float sample_s = 1.0f / fs;
    const float table_lo = path_range.lo;
    const float table_hi = path_range.hi;

    if (c.reference_mode == AVC_REF_RPM) {
        bool by_gear = false;
        for (int n = 0; n < c.n_harmonics; ++n) {
            if ((code = check_range(r, c.orders[n], 0.01f, kMaxOrder, "orders", n))) return code;
            if (c.mesh[n] < AVC_MESH_TEETH || c.mesh[n] > AVC_MESH_FINAL) {
                return r.fail(AVC_ERR_UNKNOWN_MODE, "mesh", n);
            }
            by_gear = by_gear || c.mesh[n] != AVC_MESH_TEETH;
        }
        if (!by_gear || c.teeth != 0.0f) {
            if ((code = check_range(r, c.teeth, 1.0f, kMaxTeeth, "teeth"))) return code;
        }
        if ((code = check_gearbox(r, c.gearbox, by_gear))) return code;
        if ((code = check_range(r, c.initial_rpm, 0.0f, kMaxRpm, "initial_rpm"))) return code;
        if (c.initial_gear < 0 || c.initial_gear > c.gearbox.n_gears) {
            return r.out_of_range("initial_gear", 0.0f, static_cast<float>(c.gearbox.n_gears));
        }
    } else if (c.reference_mode == AVC_REF_FIXED) {
        for (int n = 0; n < c.n_harmonics; ++n) {
            const float f = c.fixed_hz[n];
            if (!finite(f)) return r.fail(AVC_ERR_NOT_FINITE, "fixed_hz", n);
            if (f <= 0.0f || f >= 0.45f * fs || f < table_lo || f > table_hi) {
                return r.fail(AVC_ERR_FREQUENCY, "fixed_hz", n);
            }
        }
    } else {
        return r.fail(AVC_ERR_UNKNOWN_MODE, "reference_mode");
    }

    if (!finite(c.mu)) return r.fail(AVC_ERR_NOT_FINITE, "mu");
    if (!finite(c.tau_s)) return r.fail(AVC_ERR_NOT_FINITE, "tau_s");
    if (!finite(c.leakage)) return r.fail(AVC_ERR_NOT_FINITE, "leakage");
    if (c.mu < 0.0f) return r.fail(AVC_ERR_STEP_SIZE, "mu");
    if (c.mu > kMaxMu) return r.out_of_range("mu", 0.0f, kMaxMu);
    if (c.tau_s < 0.0f) return r.fail(AVC_ERR_STEP_SIZE, "tau_s");
    if (c.tau_s == 0.0f && c.mu == 0.0f) return r.fail(AVC_ERR_STEP_SIZE, "tau_s");
    // tau_s = 0 selects the raw mu; otherwise at least two samples, at most an hour.
    if (c.tau_s > 0.0f && (c.tau_s * fs < 2.0f || c.tau_s > kMaxSeconds)) {
        return r.out_of_range("tau_s", 2.0f * sample_s, kMaxSeconds);
    }
    if (c.leakage < 0.0f) return r.fail(AVC_ERR_STEP_SIZE, "leakage");
    if (c.leakage > kMaxLeakage) return r.out_of_range("leakage", 0.0f, kMaxLeakage);
    if (c.tau_s == 0.0f && c.mu * c.leakage >= 1.0f) return r.fail(AVC_ERR_STEP_SIZE, "leakage");

    if (c.step_normalisation != AVC_STEP_SCALAR && c.step_normalisation != AVC_STEP_MATRIX) {
        return r.fail(AVC_ERR_UNKNOWN_MODE, "step_normalisation");
    }
    if (c.path_tracking != AVC_TRACKING_OFF && c.path_tracking != AVC_TRACKING_ONLINE) {
        return r.fail(AVC_ERR_UNKNOWN_MODE, "path_tracking");
    }
    if (c.path_tracking == AVC_TRACKING_ONLINE) {
        // The dither is a small known excitation: at least 1 mV, at most a tenth of the
        // drive's room above V_DC. A block holds at least 64 samples and 10 ms (each half
        // of its measure window then spans 3 ms, several periods of any tone the loop
        // controls above 1 kHz; a lower tone wants a longer block); the memory spans at
        // least two blocks.
        const float room = c.v_max - c.v_dc;
        const float most_dither = 0.1f * (room > 0.0f ? room : 0.0f);
        if ((code = check_range(r, c.tracking_dither_v, 1e-3f, most_dither > 1e-3f ? most_dither : 1e-3f,
                                "tracking_dither_v"))) {
            return code;
        }
        const float shortest_block = 64.0f * sample_s > 0.01f ? 64.0f * sample_s : 0.01f;
        if ((code = check_range(r, c.tracking_block_s, shortest_block, 1.0f, "tracking_block_s"))) return code;
        if ((code = check_range(r, c.tracking_memory_s, 2.0f * c.tracking_block_s, kMaxSeconds, "tracking_memory_s"))) {
            return code;
        }
    }
    if (c.step_size != AVC_STEP_SIZE_FIXED && c.step_size != AVC_STEP_SIZE_VARIABLE) {
        return r.fail(AVC_ERR_UNKNOWN_MODE, "step_size");
    }
    if (c.step_size == AVC_STEP_SIZE_VARIABLE) {
        if ((code = check_range(r, c.step_size_floor, 0.01f, 1.0f, "step_size_floor"))) return code;
    }
    // A block of at most a twentieth of tau_s: the update then lags the per-sample one by
    // under 2.5 % of the convergence time, and tau_s holds as set. The raw mu (tau_s = 0)
    // gives no time constant to bound the block by: every sample only.
    int32_t longest_block = c.tau_s > 0.0f ? AVC_MAX_UPDATE_BLOCK : 1;
    if (c.tau_s > 0.0f) {
        const float fit = c.tau_s * fs / 20.0f;
        if (fit < static_cast<float>(longest_block)) longest_block = fit < 1.0f ? 1 : static_cast<int32_t>(fit);
    }
    if (c.update_block < 1 || c.update_block > longest_block) {
        return r.out_of_range("update_block", 1.0f, static_cast<float>(longest_block));
    }
    if (c.weight_mode < AVC_WEIGHTS_EQUAL || c.weight_mode > AVC_WEIGHTS_GIVEN) {
        return r.fail(AVC_ERR_UNKNOWN_MODE, "weight_mode");
    }
    if (c.weight_mode == AVC_WEIGHTS_GIVEN) {
        bool any = false;
        for (int s = 0; s < c.n_sensors; ++s) {
            if ((code = check_range(r, c.weights[s], 0.0f, kMaxWeight, "weights", s))) return code;
            any = any || c.weights[s] > 0.0f;
        }
        if (!any) return r.out_of_range("weights", 0.0f, kMaxWeight);
    }

    switch (c.algorithm) {
        case AVC_ALGO_SISO:
            if ((code = check_sensor(r, c.siso_sensor, c.n_sensors, "siso_sensor"))) return code;
            break;
        case AVC_ALGO_SWITCHED: {
            if (c.switch_count < 0 || c.switch_count > c.n_sensors) {
                return r.fail(AVC_ERR_SIZE, "switch_count");
            }
            uint32_t seen = 0;
            for (int q = 0; q < c.switch_count; ++q) {
                const int32_t s = c.switch_order[q];
                if ((code = check_sensor(r, s, c.n_sensors, "switch_order", q))) return code;
                if (seen & (1u << s)) return r.fail(AVC_ERR_INDEX, "switch_order", q);
                seen |= 1u << s;
            }
            // The study's lower limit: never switch at every sample.
            if ((code = check_range(r, c.switch_period_s, 2.0f * sample_s * (1.0f - 1e-3f), kMaxGuardSeconds,
                                    "switch_period_s"))) {
                return code;
            }
            break;
        }
        case AVC_ALGO_MIXED: {
            if (c.mix_group_count < 0 || c.mix_group_count > AVC_MAX_MIX_GROUPS) {
                return r.fail(AVC_ERR_SIZE, "mix_group_count");
            }
            if (c.mix_sign_mode < AVC_MIX_SIGNS_AUTO || c.mix_sign_mode > AVC_MIX_SIGNS_GIVEN) {
                return r.fail(AVC_ERR_UNKNOWN_MODE, "mix_sign_mode");
            }
            const uint32_t all = (1u << c.n_sensors) - 1u;
            for (int g = 0; g < c.mix_group_count; ++g) {
                const uint32_t mask = c.mix_group_mask[g];
                if (mask == 0 || (mask & ~all) != 0) return r.fail(AVC_ERR_INDEX, "mix_group_mask", g);
                const int32_t ref = c.mix_reference[g];
                if (ref < 0 || ref >= c.n_sensors || !(mask & (1u << ref))) {
                    return r.fail(AVC_ERR_INDEX, "mix_reference", g);
                }
                if (c.mix_sign_mode == AVC_MIX_SIGNS_GIVEN) {
                    for (int s = 0; s < c.n_sensors; ++s) {
                        if (!(mask & (1u << s))) continue;
                        const float sign = c.mix_signs[g][s];
                        if (sign != 1.0f && sign != -1.0f) {
                            return r.out_of_range("mix_signs", -1.0f, 1.0f, g * AVC_MAX_SENSORS + s);
                        }
                    }
                }
            }
            break;
        }
        case AVC_ALGO_PROJECTED:
            if ((code = check_sensor(r, c.projected_measured, c.n_sensors, "projected_measured"))) {
                return code;
            }
            if ((code = check_sensor(r, c.projected_virtual, c.n_sensors, "projected_virtual"))) {
                return code;
            }
            if (c.projected_virtual == c.projected_measured) {
                return r.fail(AVC_ERR_INDEX, "projected_virtual");
            }
            if ((code = check_range(r, c.projected_average_s, sample_s, kMaxGuardSeconds, "projected_average_s"))) {
                return code;
            }
            if (c.reference_mode == AVC_REF_FIXED) {
                for (int n = 0; n < c.n_harmonics; ++n) {
                    const float f = c.fixed_hz[n];
                    if (f < ratio_range.lo || f > ratio_range.hi) {
                        return r.fail(AVC_ERR_FREQUENCY, "fixed_hz", n);
                    }
                }
            }
            break;
        default:
            break;
    }

    if ((code = check_range(r, c.amp_gain, AVC_MIN_AMP_GAIN, AVC_MAX_AMP_GAIN, "amp_gain"))) return code;
    if ((code = check_range(r, c.dac_vref, AVC_MIN_DAC_VREF, AVC_MAX_DAC_VREF, "dac_vref"))) return code;
    const float dac_top = c.amp_gain * c.dac_vref;
    if ((code = check_range(r, c.v_min, 0.0f, dac_top, "v_min"))) return code;
    if ((code = check_range(r, c.v_max, c.v_min, kMaxActuatorVolts, "v_max"))) return code;
    if (!(c.v_max > c.v_min)) return r.out_of_range("v_max", c.v_min, kMaxActuatorVolts);
    if ((code = check_range(r, c.v_dc, c.v_min, c.v_max < dac_top ? c.v_max : dac_top, "v_dc"))) {
        return code;
    }

    if ((code = check_range(r, c.sensor_rail_low_v, -kMaxSensorVolts, 0.0f, "sensor_rail_low_v"))) return code;
    if ((code = check_range(r, c.sensor_rail_high_v, 0.0f, kMaxSensorVolts, "sensor_rail_high_v"))) return code;
    if (!(c.sensor_rail_high_v > c.sensor_rail_low_v)) {
        return r.out_of_range("sensor_rail_high_v", c.sensor_rail_low_v, kMaxSensorVolts);
    }
    if ((code = check_range(r, c.sensor_lsb_v, 1.0e-6f, 0.1f, "sensor_lsb_v"))) return code;
    if ((code = check_range(r, c.stuck_time_s, sample_s, kMaxGuardSeconds, "stuck_time_s"))) return code;

    if (c.guard_mode < AVC_GUARD_OBJECTIVE_SUM || c.guard_mode > AVC_GUARD_ANY_SENSOR) {
        return r.fail(AVC_ERR_UNKNOWN_MODE, "guard_mode");
    }
    if ((code = check_range(r, c.guard_margin_db, 0.1f, kMaxMarginDb, "guard_margin_db"))) return code;
    if ((code = check_range(r, c.guard_time_s, sample_s, kMaxGuardSeconds, "guard_time_s"))) return code;
    if ((code = check_range(r, c.fade_time_s, sample_s, kMaxGuardSeconds, "fade_time_s"))) return code;
    if ((code = check_range(r, c.level_average_s, sample_s, kMaxGuardSeconds, "level_average_s"))) return code;
    if ((code = check_range(r, c.guard_retake_fraction, 0.0f, 1.0f, "guard_retake_fraction"))) return code;
    return r.fail(AVC_OK, nullptr);
}

const char* error_name(int32_t code) {
    switch (code) {
        case AVC_OK: return "ok";
        case AVC_ERR_NULL: return "missing pointer";
        case AVC_ERR_SIZE: return "count out of range";
        case AVC_ERR_NOT_FINITE: return "not a finite number";
        case AVC_ERR_RANGE: return "value out of range";
        case AVC_ERR_STEP_SIZE: return "invalid step size";
        case AVC_ERR_FREQUENCY: return "frequency at or above 0.45 fs or outside the table";
        case AVC_ERR_TABLE_ORDER: return "table frequencies not strictly increasing";
        case AVC_ERR_INDEX: return "sensor index out of range or repeated";
        case AVC_ERR_UNKNOWN_MODE: return "unknown mode";
        case AVC_ERR_TABLE_MISSING: return "required table missing";
        default: return "unknown error";
    }
}

}  // namespace avc
