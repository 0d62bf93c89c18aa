// The board's main-loop application: the commands of the protocol (shared/avc/protocol.h)
// over the link server, the live stream and the SD log, all fed from the sample ring.
// Runs only in the main loop, never in the sample interrupt; it changes the controller
// only through the sample loop's mailbox and hold hand-over, so control never waits for
// the host, the card or this code. One job per part:
//   LinkServer    frames, answers (exactly one per request, cached for retransmissions)
//   StreamSender  the live stream
//   LogSession    the SD log
//   StagedTables  tables arriving in chunks
//   Device        what each command does, the configuration hand-over, the status
#pragma once

#include <stdint.h>

#include "avc/app/board_settings.hpp"
#include "avc/app/device_error.hpp"
#include "avc/app/harmonic_meter.hpp"
#include "avc/app/identifier.hpp"
#include "avc/app/link_server.hpp"
#include "avc/app/log_session.hpp"
#include "avc/app/sample_loop.hpp"
#include "avc/app/speed_tracker.hpp"
#include "avc/app/staged_tables.hpp"
#include "avc/app/stream_sender.hpp"
#include "avc/controller.hpp"
#include "avc/hal/hal.hpp"
#include "avc/log_format.h"
#include "avc/protocol.h"

namespace avc {

#define AVC_FIRMWARE_VERSION_MAJOR 0
#define AVC_FIRMWARE_VERSION_MINOR 7
#define AVC_FIRMWARE_VERSION_PATCH 0

// What only the board layer can do.
class BoardControl {
public:
    // Stop the sample timer (no interrupt after this returns) / start it at fs_hz
    // (false: the timer cannot make this rate exactly).
    virtual void stop_sampling() = 0;
    virtual bool start_sampling(float fs_hz) = 0;
    // Why this board cannot sample at a rate the board settings allow, or nullptr: asked
    // before the timer stops, so a refused rate leaves the running loop untouched.
    virtual const char* sample_rate_problem(float /*fs_hz*/) { return nullptr; }
    virtual uint32_t uptime_ms() = 0;
    // Bits that differ between calls and boards (for the log nonce: unique, not secret).
    virtual uint32_t random32() = 0;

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
    SpeedTracker* speed;       // the sample loop follows it
    SpeedInputs speed_inputs;  // the timebase, tachometer capture and CAN the board has
};

class Device final : public RequestHandler {
public:
    // The sample loop must already be initialised from sample_loop_config(board). False
    // when the buffers do not fit (the transmit ring: a power of two of at least 8 KiB).
    bool init(const DeviceParts& parts, const DeviceBuffers& buffers, const DeviceIdentity& identity,
              const avc_board_config_t& board);
    // One main-loop pass: receive and answer, apply pending changes, drain the ring
    // into the log and the stream, write log sectors, send.
    void poll();
    // Close the log cleanly (power-down warning, end of a virtual run).
    void shutdown();

    const avc_link_counters_t& link_counters() const { return link_.counters(); }
    const avc_board_config_t& board_config() const { return board_; }
    // What the host last asked for with SET_RPM (the virtual board's gearbox follows it
    // when the host is the speed source).
    float rpm() const { return rpm_; }
    uint8_t gear() const { return gear_; }
    uint64_t samples_seen() const { return next_sample_; }
    bool logging() const { return log_.is_open(); }
    void status(avc_msg_status_t* out) const;

    void on_request(const Frame& f) override;

private:
    enum class Pending : uint8_t { kNone, kConfigure, kSetPath };

    bool expect(const Frame& f, uint32_t size);
    void error(const Frame& f, uint8_t status, const DeviceError& e) { link_.answer_error(LinkServer::id_of(f), status, e); }
    void ok(const Frame& f, const void* payload = nullptr, uint32_t size = 0) {
        link_.answer(LinkServer::id_of(f), AVC_LINK_OK, payload, size);
    }

    void cmd_identify(const Frame& f);
    void cmd_get_config(const Frame& f);
    void cmd_set_config(const Frame& f);
    bool set_config(const Frame& f);  // false: refused, and answered with why
    bool refuse(const Frame& f, uint8_t status, const DeviceError& e) {
        error(f, status, e);
        return false;
    }
    void discard_new_tables();
    void cmd_table_write(const Frame& f);
    void cmd_table_read(const Frame& f);
    void cmd_set_rpm(const Frame& f);
    void cmd_control(const Frame& f);
    void cmd_stream(const Frame& f);
    void cmd_ident_start(const Frame& f);
    void cmd_log_start(const Frame& f);
    void cmd_log_stop(const Frame& f);
    void cmd_log_read(const Frame& f);
    void cmd_log_list(const Frame& f);
    void cmd_log_delete(const Frame& f);

    bool apply_board(const avc_board_config_t& board, DeviceError* e);
    void apply_pending();
    uint16_t idle_code() const;
    static uint16_t idle_code_of(const avc_config_t& c);
    void drain_ring();
    void on_record(const SampleRecord& r, uint64_t sample);
    void watch_events();
    avc_msg_ident_status_t ident_status() const;

    DeviceParts p_{};
    DeviceIdentity id_{};
    avc_board_config_t board_{};
    LinkServer link_;
    StreamSender stream_;
    LogSession log_;
    StagedTables tables_;

    // pending controller change, applied once the sample loop holds
    Pending pending_ = Pending::kNone;
    RequestId pending_request_{};
    avc_msg_config_t pending_config_{};

    float rpm_ = 0.0f;
    uint8_t gear_ = 0;
    bool have_gear_ = false;      // the log's view of the gear, from the records
    uint8_t record_gear_ = 0;
    uint32_t last_faults_ = 0;
    int32_t last_state_ = AVC_STATE_IDLE;
    HarmonicMeter meter_;
    uint8_t last_ident_state_ = AVC_IDENT_IDLE;
    bool ident_apply_ = false;
    bool staged_pipelined_ = false;  // the staged secondary table was measured with bus_pipeline
    bool table_sent_since_applied_[2] = {false, false};  // per table: written over the link since
                                                         // the last configuration that took it
    int16_t ident_apply_result_ = 0;
    uint32_t logs_opened_ = 0;

    // sample indexing: the ring's 32-bit ticks extended to 64 bits
    bool have_tick_ = false;
    uint32_t next_tick_ = 0;
    uint64_t next_sample_ = 0;
    float level_v2_[AVC_MAX_SENSORS] = {};
    float level_alpha_ = 0.0f;

    // read handle kept between LOG_READ requests of one file
    int32_t read_handle_ = -1;
    char read_name_[AVC_NAME_SIZE] = {};
    uint32_t read_offset_ = 0;
};

}  // namespace avc
