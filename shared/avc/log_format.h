/*
 * SD log format: the one definition the firmware's writer, the log scanner and the
 * host's reader use (cffi reads the block between the markers). Documented in
 * shared/README.md.
 *
 * A log is a sequence of records. Each record is
 *     avc_log_record_header_t | payload (length bytes) | crc32 (LE)
 * where crc32 is the IEEE CRC (as zlib.crc32) of header|payload. The magic word lets a
 * reader find the next record after damage; the record sequence number (+1 per record)
 * tells exactly which records are missing; the nonce, random per file and in every
 * record, tells this file's records from an earlier file's left in reused clusters.
 * The first record is the file header.
 * Little-endian, natural alignment, explicit reserved fields.
 */
#ifndef AVC_LOG_FORMAT_H
#define AVC_LOG_FORMAT_H

#include <stdint.h>

#include "avc/config.h"
#include "avc/protocol.h"

/* cffi:begin */
#define AVC_LOG_FORMAT_MAJOR 3        /* readers refuse another major version */
#define AVC_LOG_FORMAT_MINOR 4        /* minor versions only add record types or trailing fields */
#define AVC_LOG_MAGIC 0x32435641u     /* "AVC2" */
#define AVC_LOG_MAGIC_V1 0x52435641u  /* "AVCR": format 1, without nonces (refused, named) */
#define AVC_LOG_MAX_RECORD 4096       /* payload bytes */
#define AVC_LOG_MAX_BLOCK_SAMPLES 64
#define AVC_LOG_SECTOR 512

/* record types; readers skip types they do not know */
#define AVC_LOG_FILE_HEADER 1         /* avc_log_file_header_t */
#define AVC_LOG_DATA 2                /* avc_log_data_t, then samples, then coefficients */
#define AVC_LOG_EVENT 3               /* avc_log_event_t, then event data */
#define AVC_LOG_DROPOUT 4             /* avc_log_dropout_t */
#define AVC_LOG_SYNC 5                /* avc_log_sync_t */
#define AVC_LOG_END 6                 /* avc_log_end_t: the file was closed cleanly */

/* event codes */
#define AVC_EVENT_START 1             /* control enabled */
#define AVC_EVENT_STOP 2              /* control disabled */
#define AVC_EVENT_CONFIG 3            /* new configuration; data: avc_msg_config_t */
#define AVC_EVENT_FAULT 4             /* value: AVC_FAULT_* bits */
#define AVC_EVENT_RPM 5               /* value: rpm as float bits; gear in reserved */
#define AVC_EVENT_LOG_START 6
#define AVC_EVENT_IDENT_START 7
#define AVC_EVENT_IDENT_DONE 8

typedef struct {
    uint32_t magic;                   /* AVC_LOG_MAGIC */
    uint16_t type;                    /* AVC_LOG_* */
    uint16_t length;                  /* payload bytes, <= AVC_LOG_MAX_RECORD */
    uint32_t seq;                     /* record number in the file, from 0 */
    uint32_t nonce;                   /* the same in every record of one file */
} avc_log_record_header_t;

typedef struct {
    uint16_t format_major;
    uint16_t format_minor;
    uint32_t firmware_version;
    char firmware[24];
    char build[32];
    char board_name[24];
    uint64_t start_sample;            /* sample index of the first sample that can follow */
    float adc_volts_per_code;         /* raw ADC code * this = volts at the ADC pin */
    float dac_volts_per_code;         /* raw DAC code * this = volts at the DAC pin */
    uint32_t config_size;             /* sizeof(avc_config_t) when written */
    uint32_t controller_configured;
    char units[64];                   /* human-readable summary of the units */
    avc_board_config_t board;
    avc_config_t controller;
} avc_log_file_header_t;

/* DATA payload: this header, then n_samples x n_adc uint16 ADC codes (by channel),
 * n_samples x n_dac uint16 DAC codes, n_samples uint8 bad-channel masks padded to 4
 * bytes, then n_actuators x n_harmonics x 2 float32 coefficients (Uc, Us) at the
 * block's last sample, then (since 2.1) n_harmonics float32 tracked frequencies, Hz.
 * rpm and gear: the operating point the harmonics followed at the block's last sample. */
typedef struct {
    uint64_t first_sample;            /* sample index (extended timer tick) of sample 0 */
    uint32_t block;                   /* data block number, from 0 */
    uint16_t n_samples;
    uint8_t n_adc;
    uint8_t n_dac;
    float rpm;
    uint32_t faults;
    uint8_t state;                    /* controller state at the last sample */
    uint8_t gear;
    uint8_t n_actuators;              /* coefficient array shape */
    uint8_t n_harmonics;
    uint32_t reserved;
} avc_log_data_t;

typedef struct {
    uint64_t sample;
    uint16_t code;                    /* AVC_EVENT_* */
    uint16_t reserved;
    uint32_t value;
} avc_log_event_t;

typedef struct {
    uint64_t first_sample;            /* first sample missing */
    uint32_t count;                   /* samples missing */
    uint32_t reason;                  /* 1: sample ring overflow, 2: log buffer full */
} avc_log_dropout_t;

typedef struct {
    uint64_t sample;
    uint32_t blocks;                  /* data blocks so far */
    uint32_t uptime_ms;
} avc_log_sync_t;

typedef struct {
    uint64_t samples;                 /* samples logged */
    uint32_t blocks;
    uint32_t dropped;                 /* samples lost */
} avc_log_end_t;

/* Result of avc_log_scan: where the next intact record is. */
typedef struct {
    uint64_t offset;                  /* of the record header */
    uint64_t skipped;                 /* damaged bytes passed over before it */
    uint32_t type;
    uint32_t length;
    uint32_t seq;
    uint32_t nonce;
} avc_log_scan_t;
/* cffi:end */

#endif /* AVC_LOG_FORMAT_H */
