// The SD log of one recording (shared/avc/log_format.h): the file header with the full
// configuration, data blocks assembled from the sample ring (raw codes, DAC codes,
// bad-channel masks, the operating point and the controller's coefficients and tracked
// frequencies at the block's last sample), events, dropouts with their exact
// sample ranges, sync markers that also commit the file to the card, and the end record.
// Main loop only; the LogWriter under it never waits for the card.
#pragma once

#include <stdint.h>

#include "avc/app/log_writer.hpp"
#include "avc/app/sample_loop.hpp"
#include "avc/controller.hpp"
#include "avc/hal/hal.hpp"
#include "avc/log_format.h"
#include "avc/protocol.h"

namespace avc {

struct LogIdentity {
    const char* firmware;
    const char* build;
    const char* board;
    uint32_t firmware_version;
};

class LogSession {
public:
    enum class OpenResult : uint8_t { kOk, kExists, kFailed };

    void init(hal::FileStore& store, uint8_t* buffer, uint32_t capacity, const LogIdentity& identity,
              const SampleLoop& loop, const Controller& controller);
    // The board settings the next blocks are written with (the caller changes them only
    // while no log is open).
    void set_board(const avc_board_config_t& board) { board_ = board; }

    // An existing file is refused unless overwrite is set.
    OpenResult open(const char* name, uint32_t preallocate, uint32_t nonce, bool overwrite, uint64_t next_sample);
    void close();
    void on_record(const SampleRecord& r, uint64_t sample);
    // Samples [first, first + count) never reached the main loop.
    void lost(uint64_t first, uint32_t count);
    void event(uint16_t code, uint32_t value, const void* data, uint32_t size, uint64_t sample);
    // Write sectors (and a due sync) to the card; uptime_ms stamps the next sync markers.
    void service(uint32_t max_sectors, uint32_t uptime_ms);

    bool is_open() const { return writer_.is_open(); }
    const char* name() const { return name_; }
    uint8_t state() const { return writer_.is_open() ? static_cast<uint8_t>(AVC_LOG_RECORDING) : state_; }
    uint32_t records() const { return writer_.records(); }
    uint32_t bytes_written() const { return writer_.bytes_written(); }
    uint32_t dropped() const { return dropped_; }
    uint32_t errors() const { return writer_.write_errors() + failures_; }
    uint32_t syncs() const { return writer_.syncs(); }

private:
    bool flush_dropout();
    void note_dropout(uint64_t first, uint32_t count, uint32_t reason);
    void flush_block();

    LogWriter writer_;
    hal::FileStore* store_ = nullptr;
    const SampleLoop* loop_ = nullptr;
    const Controller* controller_ = nullptr;
    LogIdentity identity_{};
    avc_board_config_t board_{};
    float rpm_ = 0.0f;
    uint8_t gear_ = 0;
    char name_[AVC_NAME_SIZE] = {};
    uint8_t state_ = AVC_LOG_IDLE;
    uint32_t failures_ = 0;

    // the block being assembled
    uint32_t fill_ = 0;
    uint64_t first_ = 0;
    uint32_t blocks_ = 0;
    uint64_t samples_ = 0;
    uint8_t last_state_ = 0;
    uint16_t adc_[AVC_LOG_MAX_BLOCK_SAMPLES * 8];
    uint16_t dac_[AVC_LOG_MAX_BLOCK_SAMPLES * AVC_MAX_ACTUATORS];
    uint8_t bad_[AVC_LOG_MAX_BLOCK_SAMPLES + 4];
    uint32_t uptime_ms_ = 0;  // as of the last service()

    // samples lost to the log, and the dropout record not yet written
    uint32_t dropped_ = 0;
    uint64_t dropout_first_ = 0;
    uint32_t dropout_count_ = 0;
    uint32_t dropout_reason_ = 0;
};

}  // namespace avc
