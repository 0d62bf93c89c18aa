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
/* Configure a session. controller may be NULL for open-loop drive only.
 * enable_sample: sample at which the controller is enabled (it arms, then adapts). */
int32_t avc_sim_init(avc_sim_t* sim, const avc_sim_plant_t* plant, const avc_sim_faults_t* faults,
                     const avc_config_t* controller, const avc_table_t* secondary_path,
                     const avc_table_t* transmissibility, int64_t enable_sample, avc_error_t* err);
/* n samples. primary[n][n_sensors] (volts, conditioned, without bias); rpm[n] or NULL;
 * drive[n][n_actuators] open-loop actuator volts around operating_v, or NULL for the
 * controller. Outputs (any may be NULL): sensor_v[n][n_sensors] as the ADC read them
 * minus the bias; actuator_v[n][n_actuators] applied amplifier volts minus operating_v;
 * coefficients[n / decimation][n_actuators][n_harmonics][2]; state[n]. */
int32_t avc_sim_run(avc_sim_t* sim, int32_t n, const float* primary, const float* rpm, const float* drive,
                    float* sensor_v, float* actuator_v, float* coefficients, int32_t decimation,
                    uint8_t* state);
void avc_sim_counters(const avc_sim_t* sim, avc_sim_counters_t* out);
void avc_sim_controller_status(const avc_sim_t* sim, avc_status_t* out);

/* The virtual board: this kernel's plant and chips with the board's full main-loop
 * application (firmware/app/device: protocol, stream, SD logger) on a byte link (a
 * pseudo-terminal's fd) and a directory as its SD card. The caller paces it. */
typedef struct avc_vboard avc_vboard_t;
size_t avc_vboard_size(void);
int32_t avc_vboard_init(avc_vboard_t* vb, const avc_sim_plant_t* plant, const avc_sim_faults_t* faults, float fs_hz,
                        int32_t link_fd, const char* log_dir, uint32_t serial, const char* build, avc_error_t* err);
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
