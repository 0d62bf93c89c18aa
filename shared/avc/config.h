/*
 * Control core data types: configuration, tables, status, error and fault codes:
 * the one definition the firmware, the native library and the host all use.
 *
 * Plain C so that one definition serves the C++ core, the C ABI (native shared
 * library) and the Python binding (cffi reads the block between the cffi markers;
 * keep it to #define integer constants, typedefs, structs and prototypes).
 * The algorithms and their formulas: docs/CONTROL.md.
 */
#ifndef AVC_CONFIG_H
#define AVC_CONFIG_H

#include <stdint.h>

/* cffi:begin */
#define AVC_MAX_SENSORS 8
#define AVC_MAX_ACTUATORS 2
#define AVC_MAX_HARMONICS 8
#define AVC_MAX_TABLE_POINTS 1024
#define AVC_MAX_MIX_GROUPS 4
#define AVC_MAX_UPDATE_BLOCK 32      /* samples per coefficient update (update_block) */
#define AVC_MAX_GEARS 10
#define AVC_MAX_RPM 30000            /* gearbox input speed, 1/min */

/* algorithm */
#define AVC_ALGO_SISO 0
#define AVC_ALGO_SIMO 1
#define AVC_ALGO_SWITCHED 2
#define AVC_ALGO_MIXED 3
#define AVC_ALGO_PROJECTED 4

/* reference_mode */
#define AVC_REF_RPM 0
#define AVC_REF_FIXED 1

/* mesh of an rpm-synchronous harmonic: which tooth count its order counts */
#define AVC_MESH_TEETH 0   /* the configuration's teeth, whatever the gear */
#define AVC_MESH_GEAR 1    /* the engaged gear's mesh: pinion_teeth[gear - 1] per input revolution */
#define AVC_MESH_FINAL 2   /* the final drive: final_pinion_teeth x pinion/wheel of the engaged gear */

/* weight_mode (SIMO, mixed): equal b = 1; path b_s = A_s / sum_k A_k^2 (docs/CONTROL.md section 4); given */
#define AVC_WEIGHTS_EQUAL 0
#define AVC_WEIGHTS_PATH 1
#define AVC_WEIGHTS_GIVEN 2

/* mix_sign_mode */
#define AVC_MIX_SIGNS_AUTO 0
#define AVC_MIX_SIGNS_GIVEN 1

/* step_normalisation (tau_s > 0): one step size per harmonic, mu_n = 2 / (tau_s fs trace),
 * or the update multiplied by the inverse of its own (n_actuators x n_actuators) dynamics,
 * so that every direction of the coefficients converges with tau_s (docs/CONTROL.md
 * section 5). Zero is the scalar step: what firmware before this field did. */
#define AVC_STEP_SCALAR 0
#define AVC_STEP_MATRIX 1

/* path_tracking: the secondary path at each active harmonic is estimated while
 * controlling, from the response to a small known dither on the coefficients, and
 * replaces the table's value (docs/CONTROL.md section 8). Zero: the table as loaded. */
#define AVC_TRACKING_OFF 0
#define AVC_TRACKING_ONLINE 1

/* step_size: fixed (the normalised step) or variable: scaled per harmonic by how consistent
 * its updates are, down to step_size_floor at the optimum (docs/CONTROL.md section 5). */
#define AVC_STEP_SIZE_FIXED 0
#define AVC_STEP_SIZE_VARIABLE 1

/* guard_mode: which levels the divergence guard compares with their level before control */
#define AVC_GUARD_OBJECTIVE_SUM 0
#define AVC_GUARD_ANY_SENSOR 1

/* configuration error codes (returned by configure; 0 = accepted) */
#define AVC_OK 0
#define AVC_ERR_NULL 1          /* a required pointer is missing */
#define AVC_ERR_SIZE 2          /* a count is out of range */
#define AVC_ERR_NOT_FINITE 3    /* NaN or Inf in a number */
#define AVC_ERR_RANGE 4         /* a value is outside its allowed range */
#define AVC_ERR_STEP_SIZE 5     /* negative mu or tau, or leakage too large */
#define AVC_ERR_FREQUENCY 6     /* a fixed frequency at or above 0.45 fs or outside the table */
#define AVC_ERR_TABLE_ORDER 7   /* table frequencies not strictly increasing */
#define AVC_ERR_INDEX 8         /* a sensor index is out of range or repeated */
#define AVC_ERR_UNKNOWN_MODE 9  /* an enum field holds an unknown value */
#define AVC_ERR_TABLE_MISSING 10 /* the algorithm needs a table that was not given */

/* fault bits (latched until avc_clear_faults or a new configuration) */
#define AVC_FAULT_DIVERGENCE 1u       /* controlled level above its pre-control level + margin */
#define AVC_FAULT_NOT_FINITE_INPUT 2u /* NaN or Inf in a sensor sample */
#define AVC_FAULT_NOT_FINITE_STATE 4u /* NaN or Inf in coefficients or output */
#define AVC_FAULT_SENSOR_FAILED 8u    /* a sensor sat at a rail too long and was dropped */
#define AVC_FAULT_NO_ERROR_SENSOR 16u /* every sensor the algorithm needs has failed */
#define AVC_FAULT_BUS 32u             /* an SPI transfer did not complete in time: output shut down at once */
#define AVC_FAULT_SPEED_LOST 64u      /* the speed source fell silent or jumped implausibly: faded out */

/* controller state */
#define AVC_STATE_IDLE 0     /* output zero (V_DC), levels tracked */
#define AVC_STATE_ARMING 1   /* measuring the level before control */
#define AVC_STATE_RUNNING 2  /* adapting and driving */
#define AVC_STATE_FADING 3   /* fault: output ramps to zero, adaptation frozen */
#define AVC_STATE_FAULTED 4  /* output zero, coefficients reset, waiting for enable */

/* The gearbox: gear g (1-based) meshes pinion_teeth[g-1] on the input shaft with
 * wheel_teeth[g-1]; the output shaft's final drive meshes final_pinion_teeth with
 * final_wheel_teeth. Gear mesh frequency = rpm / 60 x pinion; final drive mesh =
 * rpm / 60 x pinion / wheel x final_pinion. n_gears 0: no gearbox described. */
typedef struct {
    int32_t n_gears;
    float pinion_teeth[AVC_MAX_GEARS];
    float wheel_teeth[AVC_MAX_GEARS];
    float final_pinion_teeth;
    float final_wheel_teeth;
} avc_gearbox_t;

typedef struct {
    float fs_hz;               /* sample rate of the control loop */
    int32_t n_sensors;         /* 1..AVC_MAX_SENSORS */
    int32_t n_actuators;       /* 1..AVC_MAX_ACTUATORS */
    int32_t n_harmonics;       /* 1..AVC_MAX_HARMONICS */
    int32_t algorithm;         /* AVC_ALGO_* */

    /* reference: f_n = orders[n] * teeth_n * rpm / 60 with teeth_n from mesh[n] (the fixed
     * teeth, the engaged gear's mesh or the final drive of the gearbox), or fixed_hz[n] */
    int32_t reference_mode;
    float teeth;
    float orders[AVC_MAX_HARMONICS];
    int32_t mesh[AVC_MAX_HARMONICS];   /* AVC_MESH_* */
    float fixed_hz[AVC_MAX_HARMONICS];
    float initial_rpm;
    int32_t initial_gear;              /* 0: not known (gear and final-drive harmonics off) */
    avc_gearbox_t gearbox;

    /* step size: tau_s > 0 gives mu_n = 2 / (tau_s fs sum_s b_s A_s^2) per harmonic, else mu */
    float mu;
    float tau_s;
    float leakage;             /* gamma: w <- (1 - mu gamma) w - mu g */

    int32_t weight_mode;       /* AVC_WEIGHTS_* */
    float weights[AVC_MAX_SENSORS];

    int32_t siso_sensor;

    /* switched: round-robin through switch_order[0..switch_count-1] every switch_period_s */
    int32_t switch_count;
    int32_t switch_order[AVC_MAX_SENSORS];
    float switch_period_s;

    /* mixed: e_mix,g = sum_{s in group g} sigma_s b_s e_s; gradients of all groups are summed */
    int32_t mix_group_count;
    uint32_t mix_group_mask[AVC_MAX_MIX_GROUPS];   /* bit s set: sensor s in group */
    int32_t mix_reference[AVC_MAX_MIX_GROUPS];     /* phase reference sensor of each group */
    int32_t mix_sign_mode;                         /* AVC_MIX_SIGNS_* */
    float mix_signs[AVC_MAX_MIX_GROUPS][AVC_MAX_SENSORS]; /* +1 or -1 when given */

    /* projected: predict unmeasured sensor projected_virtual from projected_measured */
    int32_t projected_measured;
    int32_t projected_virtual;
    float projected_average_s; /* time constant of the primary phasor tracker */

    /* output chain: V = v_dc + u, DAC code = round(V / amp_gain / dac_vref * 4096), at most 4095 */
    float v_dc;
    float v_min;
    float v_max;
    float amp_gain;
    float dac_vref;

    /* sensors: samples at or beyond a rail (volts, bias removed) count as stuck */
    float sensor_rail_low_v;
    float sensor_rail_high_v;
    float sensor_lsb_v;
    float stuck_time_s;

    /* divergence guard */
    int32_t guard_mode;        /* AVC_GUARD_* */
    float guard_margin_db;
    float guard_time_s;
    float fade_time_s;
    float level_average_s;     /* time constant of the e^2 averages, and length of arming */
    float guard_retake_fraction; /* re-take the reference level when a harmonic moves this
                                    fraction from where it was taken (run-ups); 0: never */

    int32_t step_normalisation;  /* AVC_STEP_*; after the fields of log format 3.0, which reads as scalar */

    /* online path tracking (fields of log format 3.2; older logs read as off) */
    int32_t path_tracking;       /* AVC_TRACKING_* */
    float tracking_dither_v;     /* dither amplitude per actuator and harmonic, volts */
    float tracking_block_s;      /* lock-in block: one estimate per harmonic per block */
    float tracking_memory_s;     /* time over which the path estimate averages */
    int32_t step_size;           /* AVC_STEP_SIZE_* */
    float step_size_floor;       /* variable step: the smallest share of the step */

    /* block adaptation (a field of log format 3.4; older logs read as 1) */
    int32_t update_block;        /* samples per coefficient update: the errors are demodulated
                                    every sample and their sum applied once per block, each
                                    harmonic at its own sample of the block; 1: every sample */
} avc_config_t;

/* A complex transfer table over frequency. Values are laid out [point][row][column]
 * (row = sensor, column = actuator for a secondary path; 1 x 1 for a transmissibility). */
typedef struct {
    int32_t n_points;
    const float* freqs_hz;
    const float* re;
    const float* im;
} avc_table_t;

typedef struct {
    int32_t code;              /* AVC_OK or AVC_ERR_* */
    int32_t index;             /* array index within the field, or -1 */
    const char* field;         /* name of the offending field (static string) */
    int32_t has_range;         /* 1: the field must lie in [lo, hi] (its physical range) */
    float lo;
    float hi;
} avc_error_t;

typedef struct {
    int32_t state;                              /* AVC_STATE_* */
    uint32_t faults;                            /* AVC_FAULT_* bits */
    uint32_t failed_sensors;                    /* bit s: sensor s dropped */
    uint32_t active_harmonics;                  /* bit n: harmonic n below 0.45 fs and in the table */
    uint32_t saturated;                         /* bit a: actuator a at its amplitude limit */
    int32_t active_switch_sensor;               /* switched: sensor adapting now, else -1 */
    uint64_t samples;                           /* samples processed since configure */
    float rpm;                                  /* the operating point the frequencies follow */
    int32_t gear;
    int32_t n_harmonics;                        /* entries of frequencies_hz and mu in use */
    float frequencies_hz[AVC_MAX_HARMONICS];
    float mu[AVC_MAX_HARMONICS];                /* step size in use per harmonic */
    float sensor_level[AVC_MAX_SENSORS];        /* averaged e^2, volts^2 */
    float objective_level;                      /* level the guard watches */
    float objective_level_before;               /* the same before control started */
    float output_gain;                          /* 1 running, ramps to 0 on fade */
    /* path tracking: the estimate's phase against the table, per harmonic (degrees,
     * arg sum conj(H_table) H_estimate over the tracked paths), and blocks since start */
    float path_phase_error_deg[AVC_MAX_HARMONICS];
    uint32_t tracking_blocks;
    float step_scale[AVC_MAX_HARMONICS];        /* variable step: the share in use (1: fixed) */
} avc_status_t;
/* cffi:end */

/* Output chain ranges shared by the validator and the identifier (float: outside the cffi block). */
#define AVC_MIN_AMP_GAIN 0.1f        /* power amplifier gain, V/V */
#define AVC_MAX_AMP_GAIN 1000.0f
#define AVC_MIN_DAC_VREF 0.5f        /* MCP4922 VREF, V: up to VDD = 5.5 V */
#define AVC_MAX_DAC_VREF 5.5f

#endif /* AVC_CONFIG_H */
