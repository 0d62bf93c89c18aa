/*
 * Wire protocol between the board (or the virtual board) and the host: the one
 * definition both sides use. The firmware includes this header; the host's cffi reads
 * the block between the cffi markers, so field names, sizes and offsets cannot drift.
 * Layout rules: little-endian, natural alignment, no implicit padding (every struct is
 * a multiple of 4 bytes with explicit reserved fields; the firmware static_asserts sizes).
 *
 * A frame on the byte stream is COBS(header | payload | crc32) followed by one 0x00.
 * crc32 is the IEEE 802.3 CRC (reflected 0xEDB88320, as zlib.crc32) of header|payload,
 * sent little-endian. See shared/README.md for the exchange rules.
 */
#ifndef AVC_PROTOCOL_H
#define AVC_PROTOCOL_H

#include <stdint.h>

#include "avc/config.h"

/* cffi:begin */
#define AVC_PROTOCOL_VERSION 7
#define AVC_CHANNEL_NAME_LEN 12        /* with its terminating NUL */
#define AVC_CHANNEL_UNIT_LEN 8
#define AVC_LINK_MAX_PAYLOAD 2048
#define AVC_LINK_HEADER_SIZE 10
#define AVC_LINK_CRC_SIZE 4
/* header + payload + crc, before COBS */
#define AVC_LINK_MAX_FRAME 2062
/* COBS adds one byte per 254 and one more; plus the 0x00 delimiter */
#define AVC_LINK_MAX_ENCODED 2072

/* frame kinds */
#define AVC_KIND_REQUEST 1   /* host -> board; the board answers every one */
#define AVC_KIND_RESPONSE 2  /* board -> host; ack = the request's seq */
#define AVC_KIND_STREAM 3    /* board -> host; sample data */
#define AVC_KIND_EVENT 4     /* board -> host; frame errors, faults, finished jobs */

/* commands (requests and their responses) */
#define AVC_CMD_IDENTIFY 1
#define AVC_CMD_GET_CONFIG 2
#define AVC_CMD_SET_CONFIG 3
#define AVC_CMD_TABLE_WRITE 4
#define AVC_CMD_TABLE_READ 5
#define AVC_CMD_SET_RPM 6
#define AVC_CMD_CONTROL 7
#define AVC_CMD_STREAM 8
#define AVC_CMD_IDENT_START 9
#define AVC_CMD_IDENT_STATUS 10
#define AVC_CMD_STATUS 11
#define AVC_CMD_LOG_START 12
#define AVC_CMD_LOG_STOP 13
#define AVC_CMD_LOG_LIST 14
#define AVC_CMD_LOG_READ 15
#define AVC_CMD_LOG_DELETE 16
#define AVC_CMD_RESET_COUNTERS 17
/* stream and event frames */
#define AVC_CMD_STREAM_DATA 128
#define AVC_CMD_EVENT_FRAME_ERROR 129 /* payload: avc_msg_frame_error_t */
#define AVC_CMD_EVENT_FAULT 130       /* payload: avc_msg_fault_event_t */
#define AVC_CMD_EVENT_IDENT_DONE 131  /* payload: avc_msg_ident_status_t */

/* result codes (header.status of a response or frame-error event) */
#define AVC_LINK_OK 0
#define AVC_LINK_ERR_CRC 1            /* frame CRC mismatch: not acted on */
#define AVC_LINK_ERR_COBS 2           /* frame not valid COBS, or too long */
#define AVC_LINK_ERR_VERSION 3        /* protocol version not supported */
#define AVC_LINK_ERR_LENGTH 4         /* header length disagrees with the frame, or payload size wrong */
#define AVC_LINK_ERR_UNKNOWN_COMMAND 5
#define AVC_LINK_ERR_KIND 6           /* a frame kind the board does not accept */
#define AVC_LINK_ERR_CONFIG 7         /* the core rejected a configuration: avc_msg_config_error_t */
#define AVC_LINK_ERR_STATE 8          /* not allowed now (e.g. identification while controlling) */
#define AVC_LINK_ERR_RANGE 9          /* a field out of range: avc_msg_config_error_t names it */
#define AVC_LINK_ERR_FILE 10          /* the file store failed */
#define AVC_LINK_ERR_NOT_FOUND 11     /* no such file or list entry */
#define AVC_LINK_ERR_BUSY 12          /* a previous change is still being applied; retry */

/* tables (TABLE_WRITE, TABLE_READ) */
/* Tables are staged on the board: SET_CONFIG hands the staged tables to the controller,
 * and an on-board identification writes its result into the staged secondary path. */
#define AVC_TABLE_SECONDARY 0         /* staged secondary path, n_sensors x n_actuators */
#define AVC_TABLE_TRANSMISSIBILITY 1  /* staged transmissibility, 1 x 1 */
/* points per TABLE chunk, sized so 8 x 2 complex values per point fit one frame */
#define AVC_TABLE_CHUNK_POINTS 15

/* CONTROL actions */
#define AVC_CONTROL_STOP 0
#define AVC_CONTROL_START 1
#define AVC_CONTROL_CLEAR_FAULTS 2

/* SET_CONFIG flags */
#define AVC_SET_CONFIG_USE_TRANSMISSIBILITY 1u
#define AVC_SET_CONFIG_BOARD_ONLY 2u  /* apply the board part; the controller stays as it is */

/* stream channel mask bits: 0..7 ADC channels (raw codes), 8..9 DAC channels (codes) */
#define AVC_STREAM_ADC_MASK 255u
#define AVC_STREAM_DAC_SHIFT 8

/* identification states */
#define AVC_IDENT_IDLE 0
#define AVC_IDENT_RUNNING 1
#define AVC_IDENT_DONE 2
#define AVC_IDENT_ABORTED 3
/* avc_msg_ident_status_t.apply_result besides 1 (taken) and -AVC_ERR_* (refused) */
#define AVC_IDENT_APPLY_NO_CONTROLLER -100

/* LOG_START flags */
#define AVC_LOG_START_OVERWRITE 1u    /* replace a file of the same name (otherwise refused) */

/* log states */
#define AVC_LOG_IDLE 0
#define AVC_LOG_RECORDING 1
#define AVC_LOG_FAILED 2

#define AVC_NAME_SIZE 32

typedef struct {
    uint8_t version;      /* AVC_PROTOCOL_VERSION */
    uint8_t kind;         /* AVC_KIND_* */
    uint16_t seq;         /* sender's frame counter: +1 per frame, gaps mean lost frames */
    uint16_t ack;         /* response: seq of the request answered; else 0 */
    uint8_t command;      /* AVC_CMD_* */
    uint8_t status;       /* AVC_LINK_* (responses, frame errors); 0 otherwise */
    uint16_t length;      /* payload bytes */
} avc_frame_header_t;

/* speed sources (avc_speed_config_t.source) */
#define AVC_SPEED_HOST 0              /* SET_RPM from the host */
#define AVC_SPEED_TACH 1              /* a tachometer on the capture pin */
#define AVC_SPEED_CAN 2               /* speed (and gear) signals on CAN1 */

/* CAN signal byte order, as a DBC file writes it (@0 / @1) */
#define AVC_CAN_MOTOROLA 0            /* big endian; start bit is the MSB in DBC numbering */
#define AVC_CAN_INTEL 1               /* little endian; start bit is the LSB */

/* A signal in a CAN frame, described the way a DBC file does: physical value =
 * raw x scale + offset. A frame with this id but another length is refused (counted). */
typedef struct {
    uint32_t frame_id;                   /* 11-bit, or 29-bit with extended */
    uint8_t extended;
    uint8_t dlc;                         /* the frame length the bench sends, 1..8 */
    uint8_t start_bit;                   /* 0..63, DBC numbering */
    uint8_t length;                      /* bits, 1..32 */
    uint8_t byte_order;                  /* AVC_CAN_MOTOROLA or AVC_CAN_INTEL */
    uint8_t is_signed;                   /* two's complement */
    uint8_t enabled;                     /* 0: not used */
    uint8_t reserved;
    float scale;
    float offset;
} avc_can_signal_t;

/* Where the board's speed and gear come from, and how they are judged. */
typedef struct {
    uint32_t source;                     /* AVC_SPEED_* */
    float timeout_s;                     /* silence longer than this: SPEED_LOST (tach, CAN); also
                                            sets the lowest tachometer speed, 60 / (ppr x timeout) */
    float max_rate_rpm_s;                /* a faster change than this is a jump, not a speed */
    float tracking_s;                    /* time constant of the speed estimate (noise vs. lag) */
    float tach_pulses_per_rev;           /* tachometer pulses per input-shaft revolution */
    float tach_glitch_fraction;          /* edges closer than this fraction of the expected
                                            interval are glitches and ignored */
    uint32_t can_bitrate;                /* 125000, 250000, 500000 or 1000000 */
    float can_latency_s;                 /* how old a speed frame is when it arrives */
    avc_can_signal_t can_speed;          /* input shaft speed, 1/min */
    avc_can_signal_t can_gear;           /* engaged gear (disabled: gear from the host) */
} avc_speed_config_t;

/* What a sensor is: recordings, logs and reports show its readings in its unit. */
typedef struct {
    char name[AVC_CHANNEL_NAME_LEN];     /* point name, e.g. "MPF1"; empty: "s<index>" */
    char unit[AVC_CHANNEL_UNIT_LEN];     /* engineering unit, e.g. "m/s^2", "ustrain"; empty: "V" */
    float volts_per_unit;                /* sensitivity at the ADC pin, V per unit; 0: volts */
} avc_channel_info_t;

/* Samples of loop latency bus_pipeline adds: a step computes on the previous sample's ADC
 * frames, and its DAC words are latched at the next tick. */
#define AVC_PIPELINE_DELAY_SAMPLES 2

/* Board settings beside the controller's: rates, the channel map, the gearbox and where
 * the speed comes from. */
typedef struct {
    float fs_hz;                         /* sample rate (the controller's fs_hz must match) */
    uint8_t adc_channels;                /* AD7928 channels converted per sample, 1..8 */
    uint8_t n_sensors;                   /* sensors in use, 1..AVC_MAX_SENSORS */
    uint8_t sensor_channel[AVC_MAX_SENSORS]; /* ADC channel of sensor s */
    uint8_t bus_pipeline;                /* 1: SPI frames overlap the computation
                                            (AVC_PIPELINE_DELAY_SAMPLES more loop latency); 0: polled */
    uint8_t reserved[1];
    float adc_vref_v;                    /* code 4096 = adc_vref_v */
    float bias_v;                        /* conditioning bias, starting estimate */
    float bias_time_s;                   /* bias tracker time constant */
    uint32_t log_block_samples;          /* samples per log data block, 1..AVC_LOG_MAX_BLOCK_SAMPLES */
    uint32_t log_sync_blocks;            /* a sync marker every this many data blocks */
    avc_gearbox_t gearbox;               /* the gearbox under test (the controller uses this one) */
    avc_speed_config_t speed;
    avc_channel_info_t sensor_info[AVC_MAX_SENSORS]; /* name, unit and sensitivity of sensor s */
    char actuator_name[AVC_MAX_ACTUATORS][AVC_CHANNEL_NAME_LEN];
} avc_board_config_t;

typedef struct {
    uint32_t protocol_version;
    uint32_t firmware_version;           /* major << 16 | minor << 8 | patch */
    char firmware[24];
    char build[32];
    char board[24];
    float fs_hz;
    uint8_t adc_channels;
    uint8_t max_sensors;
    uint8_t max_actuators;
    uint8_t max_harmonics;
    uint16_t max_table_points;
    uint16_t max_payload;
    uint32_t serial;
} avc_msg_identity_t;

typedef struct {
    avc_board_config_t board;
    avc_config_t controller;
    uint32_t flags;                      /* SET: AVC_SET_CONFIG_*; GET: 1 if the controller is configured */
} avc_msg_config_t;

/* Answer to a refused request (a rejected configuration, a field out of range, a state
 * that does not allow it): the field in full, why, and the allowed range when it has one. */
typedef struct {
    int32_t code;                        /* AVC_ERR_* from the core, or 0 */
    int32_t index;                       /* element of the field, or -1 */
    uint32_t has_range;                  /* 1: the field must lie in [lo, hi] */
    float lo;
    float hi;
    char field[48];                      /* e.g. "controller.level_average_s", "board.fs_hz" */
    char reason[76];                     /* what is wrong, when the code does not say it all */
} avc_msg_config_error_t;

/* TABLE_WRITE payload and TABLE_READ answer: a header, then count points of
 * freq_hz, then rows*cols (re, im) pairs, all float32. */
typedef struct {
    uint8_t table;                       /* AVC_TABLE_* */
    uint8_t rows;
    uint8_t cols;
    uint8_t pipelined;                   /* secondary path: 1 if measured with bus_pipeline (its
                                            loop latency); the board refuses it under the other */
    uint16_t n_points;                   /* size of the whole table */
    uint16_t first_point;                /* this chunk */
    uint16_t count;
    uint16_t reserved2;
} avc_msg_table_chunk_t;

typedef struct {
    uint8_t table;
    uint8_t reserved[3];
    uint16_t first_point;
    uint16_t count;
} avc_msg_table_read_t;

/* SET_RPM flags */
#define AVC_RPM_GEAR_ONLY 1u          /* only the gear (a tachometer or CAN gives the speed) */
#define AVC_RPM_KEEP_GEAR 2u          /* only the speed: the gear stays as it is */

typedef struct {
    float rpm;
    uint8_t gear;
    uint8_t flags;                    /* AVC_RPM_* */
    uint8_t reserved[2];
} avc_msg_rpm_t;

typedef struct {
    uint8_t action;                      /* AVC_CONTROL_* */
    uint8_t reserved[3];
} avc_msg_control_t;

typedef struct {
    uint32_t channel_mask;               /* 0 stops the stream */
    uint16_t decimation;                 /* every n-th sample, 1..1000 */
    uint16_t max_samples;                /* per frame, 0: as many as fit */
} avc_msg_stream_t;

/* STREAM_DATA payload: this header, then n_samples x popcount(channel_mask) uint16
 * values, channels in bit order. Ticks of consecutive samples differ by decimation. */
typedef struct {
    uint32_t first_tick;                 /* sample timer tick of the first sample */
    uint16_t n_samples;
    uint16_t decimation;
    uint32_t channel_mask;
    uint32_t ring_dropped;               /* samples the board's ring lost so far */
    uint32_t stream_dropped;             /* samples not streamed (link backed up) so far */
    float rpm;                           /* operating point at the frame's last sample */
    uint8_t gear;
    uint8_t n_harmonics;                 /* frequencies_hz entries in use */
    uint8_t controller_state;
    uint8_t reserved;
    float frequencies_hz[AVC_MAX_HARMONICS]; /* the controller's tracked harmonics */
} avc_msg_stream_data_t;

typedef struct {
    uint8_t actuator;                    /* 0..n_actuators-1 */
    uint8_t log_spacing;                 /* 1: log-spaced frequencies, 0: linear */
    uint8_t apply;                       /* 1: on success, becomes the controller's secondary path */
    uint8_t n_actuators;                 /* columns of the table, 1..AVC_MAX_ACTUATORS */
    uint16_t n_points;                   /* 2..AVC_MAX_TABLE_POINTS */
    uint16_t reserved2;
    float f_start_hz;
    float f_stop_hz;
    float amplitude_v;                   /* drive amplitude, amplifier volts around v_dc */
    float settle_s;                      /* wait after each frequency step */
    float measure_s;                     /* correlation window (whole periods) */
    float v_dc;                          /* output chain: code = (v_dc + u) / amp_gain / dac_vref * 4096 */
    float amp_gain;
    float dac_vref;
} avc_msg_ident_t;

typedef struct {
    uint8_t state;                       /* AVC_IDENT_* */
    uint8_t actuator;
    uint16_t point;                      /* points finished */
    uint16_t n_points;
    int16_t apply_result;                /* with apply: 0 pending or not asked, 1 the controller took it,
                                            -AVC_ERR_* it refused the table, AVC_IDENT_APPLY_NO_CONTROLLER */
} avc_msg_ident_status_t;

typedef struct {
    uint32_t rx_frames;                  /* good frames received */
    uint32_t rx_crc_errors;
    uint32_t rx_cobs_errors;             /* bad COBS or frames longer than the maximum */
    uint32_t rx_version_errors;
    uint32_t rx_length_errors;
    uint32_t rx_unknown_commands;
    uint32_t rx_seq_gaps;                /* requests missing between good frames */
    uint32_t tx_frames;
    uint32_t tx_dropped_frames;          /* stream or event frames not sent: transmit buffer short of room */
    uint32_t tx_bytes;
    uint32_t rx_retransmissions;         /* requests received again: answered from the cache, not run again */
    uint32_t tx_deferred_answers;        /* answers that waited for room (sent later, never dropped) */
} avc_link_counters_t;

/* The speed source's view: estimate and counters. */
typedef struct {
    uint32_t source;                     /* AVC_SPEED_* */
    uint32_t valid;                      /* 1: the estimate is current */
    float rpm;                           /* estimated input speed now */
    float rate_rpm_s;                    /* estimated acceleration */
    uint32_t gear;
    uint32_t lost;                       /* times the source was lost (SPEED_LOST raised) */
    uint32_t events;                     /* edges or frames taken */
    uint32_t glitches;                   /* tach: edges too close to the previous one */
    uint32_t missing;                    /* tach: pulses that never came */
    uint32_t jumps;                      /* implausible changes refused */
    uint32_t bad_values;                 /* CAN: speed or gear outside its range (ignored) */
    uint32_t foreign_frames;             /* CAN: frames of other ids (ignored) */
    uint32_t bad_length_frames;          /* CAN: frames of our ids with another length */
    uint32_t dropped;                    /* edges or frames the receive queue lost */
    uint32_t bus_errors;                 /* CAN controller errors */
} avc_speed_status_t;

typedef struct {
    avc_status_t controller;
    uint64_t samples;
    uint32_t missed_ticks;
    uint32_t late_samples;
    uint32_t last_cycles;
    uint32_t max_cycles;
    float load;                          /* mean cycles per sample / cycles per period */
    uint32_t flagged_samples;
    uint32_t adc_id_errors;
    uint32_t dac_shutdowns;
    uint32_t ring_dropped;
    uint32_t stream_dropped;
    avc_link_counters_t link;
    uint32_t log_state;                  /* AVC_LOG_* */
    uint32_t log_records;
    uint32_t log_bytes;
    uint32_t log_dropouts;               /* samples lost to the log (ring or buffer overflow) */
    uint32_t log_write_errors;
    float rpm;
    uint32_t gear;
    uint32_t configured;
    avc_msg_ident_status_t ident;
    float bias_v[AVC_MAX_SENSORS];       /* tracked conditioning bias per sensor */
    float level_v2[AVC_MAX_SENSORS];     /* mean square per sensor, bias removed, 0.1 s average
                                            (measured whether or not a controller runs) */
    uint32_t bus_timeouts;               /* SPI transfers that did not complete in time (AVC_FAULT_BUS) */
    uint32_t log_syncs;                  /* times the open log was committed to the card */
    avc_speed_status_t speed;
    /* Tone amplitude (peak, V at the ADC pin) of harmonic n at sensor s, lock-in with a 0.1 s
       average in the main loop; and the same when control last started. */
    float harmonic_level_v[AVC_MAX_HARMONICS][AVC_MAX_SENSORS];
    float harmonic_level_before_v[AVC_MAX_HARMONICS][AVC_MAX_SENSORS];
    float drive_amplitude_v[AVC_MAX_ACTUATORS]; /* sum over harmonics of |U|: peak drive around v_dc */
    float drive_limit_v;                 /* room the output chain gives: min(v_max - v_dc, v_dc - v_min) */
    uint32_t reserved_meter;
} avc_msg_status_t;

typedef struct {
    char name[AVC_NAME_SIZE];            /* plain file name, NUL-terminated */
    uint32_t preallocate_bytes;          /* 0: default */
    uint32_t flags;                      /* AVC_LOG_START_* */
    uint32_t nonce;                      /* the host's random part of the file's record nonce */
} avc_msg_log_start_t;

typedef struct {
    uint16_t index;
    uint16_t reserved;
} avc_msg_log_list_t;

typedef struct {
    uint16_t index;
    uint16_t total;                      /* files on the store */
    uint32_t size;
    char name[AVC_NAME_SIZE];
} avc_msg_log_entry_t;

/* LOG_READ request; the answer is this header then count bytes (count 0: end of file). */
typedef struct {
    char name[AVC_NAME_SIZE];
    uint32_t offset;
    uint16_t count;
    uint16_t reserved;
} avc_msg_log_read_t;

typedef struct {
    char name[AVC_NAME_SIZE];
} avc_msg_log_name_t;

typedef struct {
    uint32_t bad_frames;                 /* all frame errors so far */
    uint8_t reason;                      /* AVC_LINK_ERR_* of this one */
    uint8_t reserved[3];
} avc_msg_frame_error_t;

typedef struct {
    uint64_t sample;
    uint32_t faults;                     /* AVC_FAULT_* */
    int32_t state;
} avc_msg_fault_event_t;
/* cffi:end */

#endif /* AVC_PROTOCOL_H */
