// The board's main-loop application: the protocol handler (shared/avc/protocol.h), the
// live stream and the SD logger, all fed from the sample ring. Runs only in the main
// loop, never in the sample interrupt; it changes the controller only through the
// sample loop's mailbox and hold hand-over, so control never waits for the host, the
// card or this code. Every request gets exactly one response; every damaged frame is
// counted and answered with a frame-error event; nothing damaged is acted on.
#pragma once

#include <stdint.h>

#include "avc/app/frame_codec.hpp"
#include "avc/app/identifier.hpp"
#include "avc/app/log_writer.hpp"
#include "avc/app/sample_loop.hpp"
#include "avc/controller.hpp"
#include "avc/hal/hal.hpp"
#include "avc/log_format.h"
#include "avc/protocol.h"

namespace avc {

#define AVC_FIRMWARE_VERSION_MAJOR 0
#define AVC_FIRMWARE_VERSION_MINOR 6
#define AVC_FIRMWARE_VERSION_PATCH 0

// What only the board layer can do.
class BoardControl {
public:
    // Stop the sample timer (no interrupt after this returns) / start it at fs_hz.
    virtual void stop_sampling() = 0;
    virtual bool start_sampling(float fs_hz) = 0;
    virtual uint32_t uptime_ms() = 0;

protected:
    ~BoardControl() = default;
};

struct DeviceIdentity {
    const char* firmware;
    const char* build;
    const char* board;
    uint32_t serial;
};

// Memory the device works in, owned by the board (so the board decides where it sits:
// the Teensy puts the staged tables in OCRAM, not in the tightly coupled RAM).
struct DeviceBuffers {
    PathTable* secondary;
    ScalarTable* transmissibility;
    uint8_t* log_buffer;      // power of two, multiple of 512
    uint32_t log_capacity;
    uint8_t* tx_buffer;       // power of two
    uint32_t tx_capacity;
};

struct DeviceParts {
    SampleLoop* loop;
    Controller* controller;
    SampleQueue* queue;
    Identifier* identifier;
    Ad7928* adc;
    hal::ByteLink* link;
    hal::FileStore* store;
    BoardControl* board;
};

avc_board_config_t default_board_config();
// Checks a board configuration; on error names the field.
bool validate_board_config(const avc_board_config_t& b, const char** field);
SampleLoopConfig sample_loop_config(const avc_board_config_t& b);

class Device {
public:
    // The sample loop must already be initialised from sample_loop_config(board).
    void init(const DeviceParts& parts, const DeviceBuffers& buffers, const DeviceIdentity& identity,
              const avc_board_config_t& board);
    // One main-loop pass: receive and answer, apply pending changes, drain the ring
    // into the log and the stream, write log sectors, send.
    void poll();
    // Close the log cleanly (power-down warning, end of a virtual run).
    void shutdown();

    const avc_link_counters_t& link_counters() const { return link_; }
    const avc_board_config_t& board_config() const { return board_; }
    float rpm() const { return rpm_; }
    uint8_t gear() const { return gear_; }
    uint64_t samples_seen() const { return next_sample_; }
    bool logging() const { return log_.is_open(); }
    void status(avc_msg_status_t* out) const;

private:
    enum class Pending : uint8_t { kNone, kConfigure, kSetPath };

    void receive();
    void handle(const Frame& f);
    void respond(const Frame& request, uint8_t status, const void* payload, uint32_t size);
    void respond_error(const Frame& request, uint8_t status, int32_t code, int32_t index, const char* field);
    bool send(uint8_t kind, uint8_t command, uint8_t status, uint16_t ack, const void* payload, uint32_t size,
              uint32_t reserve);
    void flush();

    void cmd_set_config(const Frame& f);
    bool apply_board(const avc_board_config_t& board);
    void cmd_table_write(const Frame& f);
    void cmd_table_read(const Frame& f);
    void cmd_stream(const Frame& f);
    void cmd_ident_start(const Frame& f);
    void cmd_log_start(const Frame& f);
    void cmd_log_read(const Frame& f);
    void cmd_log_list(const Frame& f);
    void cmd_log_delete(const Frame& f);

    void apply_pending();
    uint16_t idle_code() const;
    static uint16_t idle_code_of(const avc_config_t& c);
    bool flush_dropout();
    void note_dropout(uint64_t first, uint32_t count, uint32_t reason);
    void drain_ring();
    void on_record(const SampleRecord& r, uint64_t sample);
    void log_block_flush();
    void log_dropout(uint64_t first, uint32_t count, uint32_t reason);
    void log_event(uint16_t code, uint32_t value, const void* data, uint32_t size);
    bool log_open(const char* name, uint32_t preallocate);
    void log_close();
    void stream_flush();
    void watch_events();

    DeviceParts p_{};
    DeviceBuffers buf_{};
    DeviceIdentity id_{};
    avc_board_config_t board_{};
    FrameDecoder decoder_;
    LogWriter log_;
    avc_link_counters_t link_{};
    uint16_t tx_seq_ = 0;
    uint16_t rx_last_seq_ = 0;
    bool rx_seen_ = false;
    uint32_t bad_frames_ = 0;
    uint32_t tx_head_ = 0;
    uint32_t tx_tail_ = 0;
    // The last response, resent as it was when its request arrives again (the host
    // retries when a response was lost): a retried request is never executed twice.
    uint8_t last_response_[AVC_LINK_MAX_ENCODED];
    uint32_t last_response_size_ = 0;
    uint32_t last_request_crc_ = 0;
    bool queue_bytes(const uint8_t* data, uint32_t size, uint32_t reserve);

    // pending controller change, applied once the sample loop holds
    Pending pending_ = Pending::kNone;
    avc_frame_header_t pending_request_{};
    avc_msg_config_t pending_config_{};
    bool pending_apply_path_ = false;

    float rpm_ = 0.0f;
    uint8_t gear_ = 0;
    uint32_t last_faults_ = 0;
    uint8_t last_ident_state_ = AVC_IDENT_IDLE;
    bool ident_apply_ = false;
    int16_t ident_apply_result_ = 0;
    avc_msg_ident_status_t ident_status() const;

    // sample indexing: the ring's 32-bit ticks extended to 64 bits
    bool have_tick_ = false;
    uint32_t next_tick_ = 0;
    uint64_t next_sample_ = 0;

    // log block being assembled
    uint32_t block_fill_ = 0;
    uint64_t block_first_ = 0;
    uint32_t blocks_ = 0;
    uint32_t log_dropped_ = 0;
    uint64_t dropout_first_ = 0;
    uint32_t dropout_count_ = 0;
    uint32_t dropout_reason_ = 0;
    uint64_t logged_samples_ = 0;
    uint32_t log_failures_ = 0;
    uint8_t log_state_ = AVC_LOG_IDLE;
    char log_name_[AVC_NAME_SIZE] = {};
    uint16_t block_adc_[AVC_LOG_MAX_BLOCK_SAMPLES * 8];
    uint16_t block_dac_[AVC_LOG_MAX_BLOCK_SAMPLES * AVC_MAX_ACTUATORS];
    uint8_t block_bad_[AVC_LOG_MAX_BLOCK_SAMPLES + 4];
    uint8_t last_state_ = 0;
    float level_v2_[AVC_MAX_SENSORS] = {};
    float level_alpha_ = 0.0f;

    // stream frame being assembled
    uint32_t stream_mask_ = 0;
    uint16_t stream_decimation_ = 1;
    uint16_t stream_capacity_ = 0;  // samples per frame
    uint8_t stream_channels_ = 0;
    uint16_t stream_fill_ = 0;
    uint32_t stream_first_tick_ = 0;
    uint32_t stream_dropped_ = 0;
    uint16_t stream_values_[(AVC_LINK_MAX_PAYLOAD - sizeof(avc_msg_stream_data_t)) / 2];

    // read handle kept between LOG_READ requests of one file
    int32_t read_handle_ = -1;
    char read_name_[AVC_NAME_SIZE] = {};
    uint32_t read_offset_ = 0;
};

}  // namespace avc
