/*
 * C ABI of the simulator's closed-loop kernel (libavc_sim).
 *
 * Per sample: the plant's sensor voltages go into a word-level AD7928 model, the
 * firmware's own sample loop (drivers, controller) reads it over a virtual SPI bus and
 * writes a word-level MCP4922 model, the amplifier and the coupled plant respond.
 * The plant is the exact discrete modal form built in Python (avc_sim.plant):
 * z[k+1] = lam z[k] + beta u[k], displacement y = Re(c z), then the conditioning
 * filters (second-order sections) per sensor. The primary vibration, already through
 * the same filters, arrives as an input array.
 */
#ifndef AVC_SIM_H
#define AVC_SIM_H

#include <stdint.h>

#include "avc/config.h"
#include "avc/protocol.h"

#ifdef __cplusplus
extern "C" {
#endif

/* cffi:begin */
#define AVC_SIM_MAX_MODES 512
#define AVC_SIM_MAX_SECTIONS 4

#define AVC_SIM_SENSOR_OK 0
#define AVC_SIM_SENSOR_STUCK_LOW 1     /* output at 0 V (ADC code 0) */
#define AVC_SIM_SENSOR_STUCK_HIGH 2    /* output at the ADC's full scale */
#define AVC_SIM_SENSOR_DISCONNECTED 3  /* charge amplifier without input: bias only */

typedef struct {
    int32_t n_modes;
    int32_t n_sensors;
    int32_t n_actuators;
    const double* lam_re;   /* [n_modes] */
    const double* lam_im;
    const double* beta_re;  /* [n_modes][n_actuators], per actuator volt */
    const double* beta_im;
    const double* c_re;     /* [n_sensors][n_modes], sensor volts before conditioning */
    const double* c_im;
    int32_t n_sections;
    const double* sos;      /* [n_sensors][n_sections][6]: b0 b1 b2 a0 a1 a2 */
    float bias_v;           /* conditioning output bias */
    float adc_vref_v;       /* AD7928 REFIN */
    float dac_vref_v;       /* MCP4922 VREF */
    float amp_gain;         /* power amplifier V/V */
    float amp_min_v;        /* amplifier output clip */
    float amp_max_v;
    float operating_v;      /* actuator DC the plant is linearised around (V_DC) */
    int32_t adc_channel[AVC_MAX_SENSORS]; /* ADC channel of each sensor */
    int32_t bus_pipeline;   /* 1: the board's pipelined buses (AVC_PIPELINE_DELAY_SAMPLES more
                               latency); actuator_v is then what each step commanded */
} avc_sim_plant_t;

typedef struct {
    int32_t sensor_fault[AVC_MAX_SENSORS];
    int64_t sensor_fault_sample[AVC_MAX_SENSORS];   /* first sample of the fault */
    int64_t actuator_dead_sample[AVC_MAX_ACTUATORS]; /* -1: never */
} avc_sim_faults_t;

typedef struct {
    uint64_t samples;
    uint32_t adc_frames;
    uint32_t adc_protocol_errors;   /* malformed words and timing violations seen by the ADC model */
    uint32_t dac_protocol_errors;   /* the same for the DAC model (LDAC timing included) */
    uint32_t timing_violations;     /* data-sheet timing parameters violated, both chips */
    uint32_t bus_timeouts;          /* transfers that did not complete in time */
    uint32_t adc_id_errors;
    uint32_t dac_words;
    uint32_t dac_latches;
    uint32_t dac_shutdown_words;
    uint32_t missed_ticks;
    uint32_t flagged_samples;
    uint32_t ring_dropped;
    uint32_t amp_clipped_samples;
} avc_sim_counters_t;

typedef struct avc_sim avc_sim_t;

size_t avc_sim_size(void);
/* Storage for avc_sim_t must be aligned to this (the plant's vector rows). */
size_t avc_sim_align(void);
/* Configure a session. controller may be NULL for open-loop drive only.
 * enable_sample: sample at which the controller is enabled (it arms, then adapts). */
int32_t avc_sim_init(avc_sim_t* sim, const avc_sim_plant_t* plant, const avc_sim_faults_t* faults,
                     const avc_config_t* controller, const avc_table_t* secondary_path,
                     const avc_table_t* transmissibility, int64_t enable_sample, avc_error_t* err);
/* n samples. primary[n][n_sensors] (volts, conditioned, without bias); rpm[n] or NULL;
 * drive[n][n_actuators] open-loop actuator volts around operating_v, or NULL for the
 * controller. Outputs (any may be NULL): sensor_v[n][n_sensors] as the ADC read them
 * minus the bias; actuator_v[n][n_actuators] applied amplifier volts minus operating_v;
 * coefficients[n / decimation][n_actuators][n_harmonics][2]; operating[n / decimation]
 * [2 + n_harmonics]: the rpm, gear and frequencies the controller follows; state[n]. */
int32_t avc_sim_run(avc_sim_t* sim, int32_t n, const float* primary, const float* rpm, const float* drive,
                    float* sensor_v, float* actuator_v, float* coefficients, float* operating,
                    int32_t decimation, uint8_t* state);
/* A plant that changes slowly while it runs (a housing that warms up, a joint that
 * settles): new eigenvalues and input vectors for the same n_modes, the modal state kept. */
int32_t avc_sim_set_modes(avc_sim_t* sim, const double* lam_re, const double* lam_im, const double* beta_re,
                          const double* beta_im);
/* The plant alone (modes and conditioning filters, no chips, no firmware) for n samples
 * at a held input u[n_actuators] (volts around operating_v): its share of a sample, for
 * benchmarks. last_output[n_sensors] (or NULL): the conditioned secondary volts of the
 * last sample. The plant's state moves on and the sample count does not: a session used
 * for this is not run afterwards. */
int32_t avc_sim_advance_plant(avc_sim_t* sim, int32_t n, const double* u, double* last_output);
void avc_sim_counters(const avc_sim_t* sim, avc_sim_counters_t* out);
void avc_sim_controller_status(const avc_sim_t* sim, avc_status_t* out);
/* Multiplications per sample of the controller now (0 when there is none): as configured,
   less when it has dropped a sensor. */
int32_t avc_sim_multiplications_per_sample(const avc_sim_t* sim);

/* A CAN frame on the simulated bench's bus: it has arrived (its last bit is on the
 * wire) at t_s since sample 0. */
typedef struct {
    double t_s;
    uint32_t id;
    uint8_t extended;
    uint8_t dlc;
    uint8_t reserved[2];
    uint8_t data[8];
} avc_sim_can_frame_t;

/* The board's own speed source instead of the rpm array (tachometer or CAN): the
 * firmware's tracker follows the edges and frames scheduled below, through the same HAL
 * interfaces the board's capture and CAN drivers fill. gearbox: the controller's. The
 * bench's CAN bus runs at can_bus_bitrate (a board set to another one receives nothing). */
int32_t avc_sim_set_speed_source(avc_sim_t* sim, const avc_speed_config_t* speed, const avc_gearbox_t* gearbox,
                                 uint32_t can_bus_bitrate, avc_error_t* err);
/* Events in time order, ahead of the samples that reach them; returns how many fit. */
int32_t avc_sim_schedule_edges(avc_sim_t* sim, const double* t_s, int32_t n);
int32_t avc_sim_schedule_can(avc_sim_t* sim, const avc_sim_can_frame_t* frames, int32_t n);
/* The engaged gear, as the host would post it (the controller follows it at once with
 * the rpm array; through the tracker otherwise, unless CAN gives the gear). */
void avc_sim_set_gear(avc_sim_t* sim, int32_t gear);
/* Clear latched faults and enable again (what `avc clear` then `avc start` do). */
void avc_sim_restart(avc_sim_t* sim);
void avc_sim_speed_status(const avc_sim_t* sim, avc_speed_status_t* out);

/* The virtual board: this kernel's plant and chips with the board's full main-loop
 * application (firmware/app/device: protocol, stream, SD logger) on a byte link (a
 * pseudo-terminal's fd) and a directory as its SD card. The caller paces it. */
typedef struct avc_vboard avc_vboard_t;
size_t avc_vboard_size(void);
size_t avc_vboard_align(void);
/* board: the board settings it starts with (NULL: the defaults at the plant's rate and
 * channel map), e.g. a speed source and the gearbox of the simulated bench. */
int32_t avc_vboard_init(avc_vboard_t* vb, const avc_sim_plant_t* plant, const avc_sim_faults_t* faults, float fs_hz,
                        int32_t link_fd, const char* log_dir, uint32_t serial, const char* build,
                        const avc_board_config_t* board, avc_error_t* err);
/* The simulated bench's tachometer edges and CAN frames (as avc_sim_schedule_*). */
int32_t avc_vboard_schedule_edges(avc_vboard_t* vb, const double* t_s, int32_t n);
int32_t avc_vboard_schedule_can(avc_vboard_t* vb, const avc_sim_can_frame_t* frames, int32_t n);
void avc_vboard_set_can_bus_bitrate(avc_vboard_t* vb, uint32_t bitrate);
/* The board settings in use (the host may have changed them). */
void avc_vboard_board_config(const avc_vboard_t* vb, avc_board_config_t* out);
/* n samples of primary[n][n_sensors]; the device's main loop runs every poll_every samples. */
int32_t avc_vboard_run(avc_vboard_t* vb, int32_t n, const float* primary, int32_t poll_every);
void avc_vboard_poll(avc_vboard_t* vb);
float avc_vboard_fs(const avc_vboard_t* vb);
float avc_vboard_rpm(const avc_vboard_t* vb);
int32_t avc_vboard_gear(const avc_vboard_t* vb);
void avc_vboard_status(const avc_vboard_t* vb, avc_msg_status_t* out);
void avc_vboard_shutdown(avc_vboard_t* vb);
/* The chips' view: protocol errors and data-sheet timing violations so far. */
void avc_vboard_counters(const avc_vboard_t* vb, avc_sim_counters_t* out);
/* cffi:end */

#ifdef __cplusplus
}
#endif

#endif
