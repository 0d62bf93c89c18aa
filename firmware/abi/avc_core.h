/*
 * C ABI of the AVC control core (native shared library libavc_core).
 *
 * The caller owns the controller's storage: allocate avc_controller_size() bytes aligned
 * to avc_controller_align(), then call avc_controller_init(). No function allocates.
 * Every function that can fail returns AVC_OK or an AVC_ERR_* code and fills the
 * optional avc_error_t with the offending field; on failure nothing changes.
 * Types, limits and codes: avc/config.h. Formulas: docs/CONTROL.md.
 */
#ifndef AVC_CORE_H
#define AVC_CORE_H

#include <stddef.h>
#include <stdint.h>

#include "avc/config.h"
#include "avc/log_format.h"

#ifdef __cplusplus
extern "C" {
#endif

/* cffi:begin */
typedef struct avc_controller avc_controller_t;

/* Build identity: "<semver>+<git describe or 'unknown'>". */
const char* avc_version(void);

size_t avc_controller_size(void);
size_t avc_controller_align(void);
/* Unconfigured controller in caller storage: step() does nothing until configure. */
void avc_controller_init(avc_controller_t* ctrl);

/* Every field at its default (docs/CONTROL.md defaults; 20 kHz, SISO, 2500 Hz, tau 0.1 s). */
void avc_default_config(avc_config_t* cfg);
/* Check without applying. */
int32_t avc_validate(const avc_config_t* cfg, const avc_table_t* secondary_path,
                     const avc_table_t* transmissibility, avc_error_t* err);
/* Apply a configuration with its tables (transmissibility: projected only, else NULL).
 * Coefficients restart from zero; a running controller re-arms. */
int32_t avc_configure(avc_controller_t* ctrl, const avc_config_t* cfg,
                      const avc_table_t* secondary_path, const avc_table_t* transmissibility,
                      avc_error_t* err);
/* New secondary path of the same shape; coefficients are kept. */
int32_t avc_set_secondary_path(avc_controller_t* ctrl, const avc_table_t* secondary_path,
                               avc_error_t* err);
void avc_set_rpm(avc_controller_t* ctrl, float rpm);
/* rpm and the engaged gear (0: not known) for gear-mesh and final-drive harmonics. */
void avc_set_operating_point(avc_controller_t* ctrl, float rpm, int32_t gear);
int32_t avc_set_fixed_frequencies(avc_controller_t* ctrl, const float* hz, int32_t count,
                                  avc_error_t* err);

void avc_enable(avc_controller_t* ctrl);
void avc_disable(avc_controller_t* ctrl);
void avc_clear_faults(avc_controller_t* ctrl);

/* One sample: e[n_sensors] in volts (bias removed); u[n_actuators] volts around v_dc and
 * dac[n_actuators] codes out (either may be NULL). */
void avc_step(avc_controller_t* ctrl, const float* e, float* u, uint16_t* dac);
/* n samples: e[n][n_sensors] in, u[n][n_actuators] and dac[n][n_actuators] out. */
void avc_process_block(avc_controller_t* ctrl, int32_t n, const float* e, float* u,
                       uint16_t* dac);

/* out[n_actuators][n_harmonics][2] = (Uc, Us), switched sets summed. */
void avc_get_coefficients(const avc_controller_t* ctrl, float* out);
void avc_get_status(const avc_controller_t* ctrl, avc_status_t* out);
void avc_get_config(const avc_controller_t* ctrl, avc_config_t* out);
int32_t avc_multiplications_per_sample(const avc_controller_t* ctrl);
const char* avc_error_name(int32_t code);

/* Log files (shared/avc/log_format.h): the next intact record at or after offset.
 * Returns 1 and fills out, or 0 when no intact record is left. */
int32_t avc_log_scan(const uint8_t* data, uint64_t size, uint64_t offset, avc_log_scan_t* out);
/* CRC-32 as the firmware computes it (frames and log records). */
uint32_t avc_crc32(const uint8_t* data, size_t size);
/* One link frame, encoded as the firmware sends it (COBS, CRC, delimiter); returns the
 * bytes written to out (capacity AVC_LINK_MAX_ENCODED), 0 if the payload is too long. */
size_t avc_encode_frame(const avc_frame_header_t* header, const uint8_t* payload, size_t size, uint8_t* out);

/* The Teensy board's SPI bus settings, as its board layer computes them from the chips'
 * data-sheet needs (firmware/board/teensy41/board_timing.hpp), and what they put on the
 * wires. bus: 0 the AD7928's (LPSPI4), 1 the MCP4922's (LPSPI3). */
typedef struct {
    int32_t ok;                    /* 1: every need met within the register fields */
    int32_t mode;                  /* SPI mode, CPOL << 1 | CPHA */
    int32_t prescale;              /* LPSPI TCR PRESCALE */
    int32_t sckdiv;                /* LPSPI CCR fields */
    int32_t pcssck;
    int32_t sckpcs;
    int32_t dbt;
    uint32_t functional_clock_hz;  /* LPSPI clock before the prescaler */
    uint32_t input_setup_ns;       /* MCU input setup assumed for MISO */
    uint32_t margin_ns;            /* added to every data-sheet minimum */
    uint32_t sck_period_ps;
    uint32_t sck_first_half_ps;    /* leading to trailing edge of a clock */
    uint32_t cs_to_first_edge_ps;
    uint32_t last_edge_to_cs_ps;
    uint32_t min_cs_high_ps;
    uint32_t ldac_setup_ns;        /* MCP4922 bus: the driver's wait from CS rise to LDAC fall */
    uint32_t ldac_pulse_ns;        /* and its LDAC low time */
    uint32_t sample_path_cpu_ns;   /* the sample path's own time beside the buses (no controller) */
    float highest_rate_8ch_hz;     /* the board refuses faster rates (8 channels, polled buses) */
    float highest_pipelined_rate_8ch_hz; /* the same with bus_pipeline */
    uint32_t highest_exact_rate_8ch_hz;  /* the fastest rate at most highest_rate_8ch_hz the sample timer makes */
    uint32_t highest_exact_pipelined_rate_8ch_hz; /* ... at most highest_pipelined_rate_8ch_hz */
} avc_bus_timing_t;
void avc_board_bus_timing(int32_t bus, avc_bus_timing_t* out);
/* 1 when the board's sample timer makes fs_hz exactly (its clock divided by a whole count). */
int32_t avc_sample_rate_exact(double fs_hz);
/* The fastest rate at most limit_hz that the sample timer makes exactly (0: none). */
uint32_t avc_highest_exact_rate_hz(double limit_hz);
/* The controller's own reading of a secondary-path table (rows x cols) at count frequencies
 * inside it: magnitude and unwrapped phase, each linear between points (TransferTable).
 * re, im: count x rows x cols. AVC_ERR_RANGE for an invalid table or a frequency outside it.
 * Host checks only (not reentrant: one table's worth of static state). */
int32_t avc_table_interpolate(const avc_table_t* table, int32_t rows, int32_t cols, const float* f_hz,
                              int32_t count, float* re, float* im, avc_error_t* err);

/* A CAN signal out of a frame's data, decoded by the board's own code (avc_can_signal_t:
 * the DBC description): AVC_OK and the physical value, or AVC_ERR_RANGE when the signal
 * does not fit in dlc bytes. raw: the bits, sign-extended for a signed signal. */
int32_t avc_can_signal_decode(const avc_can_signal_t* signal, const uint8_t* data, uint8_t dlc, int64_t* raw,
                              float* value);
/* The firmware's default board settings, and its check of a set (AVC_OK, or
 * AVC_ERR_RANGE with the error the board would answer: field in full, reason, range). */
void avc_default_board_config(avc_board_config_t* out);
int32_t avc_board_config_check(const avc_board_config_t* board, avc_msg_config_error_t* out);
/* The board's check of a signal layout: AVC_OK, or AVC_ERR_RANGE with the field. */
int32_t avc_can_signal_check(const avc_can_signal_t* signal, avc_error_t* err);
/* cffi:end */

#ifdef __cplusplus
}
#endif

#endif /* AVC_CORE_H */
