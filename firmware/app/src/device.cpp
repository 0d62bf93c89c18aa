#include "avc/app/device.hpp"

#include <string.h>

namespace avc {

namespace {

constexpr uint32_t kReserveForResponses = 2u * AVC_LINK_MAX_ENCODED;  // stream never takes this
constexpr uint32_t kMaxRxPerPoll = 4096;
constexpr uint32_t kLogPreallocateDefault = 64u * 1024u * 1024u;
constexpr uint32_t kSectorsPerPoll = 8;
constexpr uint32_t kStreamMaxAgeTicks = 200;  // send a partly filled frame after 200 samples

static_assert(sizeof(avc_msg_stream_data_t) == 20, "stream header layout");
static_assert(sizeof(avc_msg_table_chunk_t) == 12, "table chunk layout");
static_assert(sizeof(avc_board_config_t) % 4 == 0, "board config layout");
static_assert(sizeof(avc_msg_status_t) % 8 == 0, "status layout");
static_assert(sizeof(avc_log_file_header_t) + 16 <= AVC_LOG_MAX_RECORD, "file header fits a record");
static_assert(sizeof(avc_msg_config_t) + sizeof(avc_log_event_t) <= AVC_LOG_MAX_RECORD, "config event fits");
static_assert(sizeof(avc_msg_config_t) <= AVC_LINK_MAX_PAYLOAD, "config fits a frame");
static_assert(sizeof(avc_msg_status_t) <= AVC_LINK_MAX_PAYLOAD, "status fits a frame");

// Bounded copy that always terminates (truncating, never overrunning).
void copy_name(char* dst, const char* src, size_t size) {
    size_t i = 0;
    for (; src != nullptr && i + 1 < size && src[i] != '\0'; ++i) dst[i] = src[i];
    for (; i < size; ++i) dst[i] = '\0';
}

// A request's name field: NUL-terminated inside the field, a plain non-empty name.
bool valid_name(const char* name) {
    const void* end = memchr(name, 0, AVC_NAME_SIZE);
    if (end == nullptr || name[0] == '\0') return false;
    for (const char* c = name; *c != '\0'; ++c) {
        if (*c == '/' || *c == '\\' || static_cast<unsigned char>(*c) < 0x20) return false;
    }
    return strcmp(name, ".") != 0 && strcmp(name, "..") != 0;
}

uint32_t popcount(uint32_t x) {
    uint32_t n = 0;
    for (; x != 0; x &= x - 1u) ++n;
    return n;
}

}  // namespace

avc_board_config_t default_board_config() {
    avc_board_config_t b{};
    b.fs_hz = 20000.0f;
    b.adc_channels = 8;
    b.n_sensors = 8;
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) b.sensor_channel[s] = static_cast<uint8_t>(s);
    b.adc_vref_v = 2.5f;
    b.bias_v = 1.65f;
    b.bias_time_s = 2.0f;
    b.log_block_samples = 20;
    b.log_sync_blocks = 100;
    return b;
}

bool validate_board_config(const avc_board_config_t& b, const char** field) {
    auto bad = [field](const char* name) {
        *field = name;
        return false;
    };
    if (!(b.fs_hz >= 1000.0f && b.fs_hz <= 200000.0f)) return bad("board.fs_hz");
    if (b.adc_channels < 1 || b.adc_channels > 8) return bad("board.adc_channels");
    if (b.n_sensors < 1 || b.n_sensors > AVC_MAX_SENSORS) return bad("board.n_sensors");
    for (int s = 0; s < b.n_sensors; ++s) {
        if (b.sensor_channel[s] >= b.adc_channels) return bad("board.sensor_channel");
        for (int t = 0; t < s; ++t) {
            if (b.sensor_channel[t] == b.sensor_channel[s]) return bad("board.sensor_channel");
        }
    }
    if (!(b.adc_vref_v > 0.5f && b.adc_vref_v <= 5.0f)) return bad("board.adc_vref_v");
    if (!(b.bias_v > 0.0f && b.bias_v < b.adc_vref_v)) return bad("board.bias_v");
    if (!(b.bias_time_s > 0.0f && b.bias_time_s < 3600.0f)) return bad("board.bias_time_s");
    if (b.log_block_samples < 1 || b.log_block_samples > AVC_LOG_MAX_BLOCK_SAMPLES) {
        return bad("board.log_block_samples");
    }
    if (b.log_sync_blocks < 1) return bad("board.log_sync_blocks");
    return true;
}

SampleLoopConfig sample_loop_config(const avc_board_config_t& b) {
    SampleLoopConfig c;
    c.fs_hz = b.fs_hz;
    c.adc_channels = b.adc_channels;
    c.n_sensors = b.n_sensors;
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) c.sensor_channel[s] = b.sensor_channel[s];
    c.adc_vref_v = b.adc_vref_v;
    c.bias_v = b.bias_v;
    c.bias_time_s = b.bias_time_s;
    return c;
}

void Device::init(const DeviceParts& parts, const DeviceBuffers& buffers, const DeviceIdentity& identity,
                  const avc_board_config_t& board) {
    p_ = parts;
    buf_ = buffers;
    id_ = identity;
    board_ = board;
    decoder_.reset();
    log_.init(*p_.store, buf_.log_buffer, buf_.log_capacity);
    p_.loop->attach_identifier(p_.identifier);
    level_alpha_ = 1.0f / (0.1f * board_.fs_hz);  // the loop was started by the board layer
    buf_.secondary->n_points = 0;
    buf_.transmissibility->n_points = 0;
}

// ---------------------------------------------------------------- link

bool Device::queue_bytes(const uint8_t* data, uint32_t n, uint32_t reserve) {
    const uint32_t free_bytes = buf_.tx_capacity - (tx_head_ - tx_tail_);
    if (n == 0 || n + reserve > free_bytes) {
        ++link_.tx_dropped_frames;
        return false;
    }
    const uint32_t at = tx_head_ & (buf_.tx_capacity - 1u);
    const uint32_t first = n < buf_.tx_capacity - at ? n : buf_.tx_capacity - at;  // up to the ring's end
    memcpy(buf_.tx_buffer + at, data, first);
    memcpy(buf_.tx_buffer, data + first, n - first);
    tx_head_ += n;
    ++link_.tx_frames;
    return true;
}

bool Device::send(uint8_t kind, uint8_t command, uint8_t status, uint16_t ack, const void* payload, uint32_t size,
                  uint32_t reserve) {
    uint8_t encoded[AVC_LINK_MAX_ENCODED];
    avc_frame_header_t h{AVC_PROTOCOL_VERSION, kind, tx_seq_, ack, command, status, 0};
    const uint32_t n = static_cast<uint32_t>(encode_frame(h, static_cast<const uint8_t*>(payload), size, encoded));
    if (!queue_bytes(encoded, n, reserve)) return false;
    ++tx_seq_;
    if (kind == AVC_KIND_RESPONSE) {
        memcpy(last_response_, encoded, n);
        last_response_size_ = n;
    }
    return true;
}

void Device::flush() {
    while (tx_head_ != tx_tail_) {
        const uint32_t at = tx_tail_ & (buf_.tx_capacity - 1u);
        uint32_t n = tx_head_ - tx_tail_;
        if (n > buf_.tx_capacity - at) n = buf_.tx_capacity - at;
        const uint32_t w = p_.link->write(buf_.tx_buffer + at, n);
        tx_tail_ += w;
        link_.tx_bytes += w;
        if (w < n) break;  // the host is not taking more now; try next pass
    }
}

void Device::respond(const Frame& request, uint8_t status, const void* payload, uint32_t size) {
    send(AVC_KIND_RESPONSE, request.header.command, status, request.header.seq, payload, size, 0);
}

void Device::respond_error(const Frame& request, uint8_t status, int32_t code, int32_t index, const char* field) {
    avc_msg_config_error_t e{};
    e.code = code;
    e.index = index;
    copy_name(e.field, field, sizeof(e.field));
    respond(request, status, &e, sizeof(e));
}

void Device::receive() {
    uint8_t bytes[256];
    uint32_t total = 0;
    while (total < kMaxRxPerPoll) {
        const uint32_t n = p_.link->read(bytes, sizeof(bytes));
        if (n == 0) break;
        total += n;
        for (uint32_t i = 0; i < n; ++i) {
            const FrameResult r = decoder_.push(bytes[i]);
            if (r == FrameResult::kFrame) {
                handle(decoder_.frame());
            } else if (r == FrameResult::kError) {
                switch (decoder_.error()) {
                    case AVC_LINK_ERR_CRC: ++link_.rx_crc_errors; break;
                    case AVC_LINK_ERR_VERSION: ++link_.rx_version_errors; break;
                    case AVC_LINK_ERR_LENGTH: ++link_.rx_length_errors; break;
                    default: ++link_.rx_cobs_errors; break;
                }
                avc_msg_frame_error_t ev{++bad_frames_, decoder_.error(), {0, 0, 0}};
                send(AVC_KIND_EVENT, AVC_CMD_EVENT_FRAME_ERROR, decoder_.error(), 0, &ev, sizeof(ev), 0);
            }
        }
    }
}

void Device::handle(const Frame& f) {
    const avc_frame_header_t& h = f.header;
    if (h.kind != AVC_KIND_REQUEST) {
        ++link_.rx_unknown_commands;
        respond(f, AVC_LINK_ERR_KIND, nullptr, 0);
        return;
    }
    ++link_.rx_frames;
    if (rx_seen_ && h.seq == rx_last_seq_ && f.crc == last_request_crc_) {
        // A retransmission: answer again with the same bytes, do not act again (a
        // change still being applied answers when it is done).
        if (pending_ != Pending::kNone && pending_request_.seq == h.seq) return;
        if (last_response_size_ > 0) queue_bytes(last_response_, last_response_size_, 0);
        return;
    }
    if (rx_seen_ && h.seq != static_cast<uint16_t>(rx_last_seq_ + 1u)) {
        // A small jump is lost requests; a large one is a new host session.
        const uint16_t gap = static_cast<uint16_t>(h.seq - rx_last_seq_ - 1u);
        if (gap < 1024u) link_.rx_seq_gaps += gap;
    }
    rx_seen_ = true;
    rx_last_seq_ = h.seq;
    last_request_crc_ = f.crc;
    last_response_size_ = 0;
    auto expect = [&](uint32_t size) {
        if (h.length == size) return true;
        ++link_.rx_length_errors;
        respond(f, AVC_LINK_ERR_LENGTH, nullptr, 0);
        return false;
    };
    if (pending_ != Pending::kNone && (h.command == AVC_CMD_SET_CONFIG || h.command == AVC_CMD_CONTROL ||
                                       h.command == AVC_CMD_IDENT_START || h.command == AVC_CMD_TABLE_WRITE)) {
        respond(f, AVC_LINK_ERR_BUSY, nullptr, 0);
        return;
    }
    switch (h.command) {
        case AVC_CMD_IDENTIFY: {
            if (!expect(0)) return;
            avc_msg_identity_t m{};
            m.protocol_version = AVC_PROTOCOL_VERSION;
            m.firmware_version = (AVC_FIRMWARE_VERSION_MAJOR << 16) | (AVC_FIRMWARE_VERSION_MINOR << 8) |
                                 AVC_FIRMWARE_VERSION_PATCH;
            copy_name(m.firmware, id_.firmware, sizeof(m.firmware));
            copy_name(m.build, id_.build, sizeof(m.build));
            copy_name(m.board, id_.board, sizeof(m.board));
            m.fs_hz = board_.fs_hz;
            m.adc_channels = board_.adc_channels;
            m.max_sensors = AVC_MAX_SENSORS;
            m.max_actuators = AVC_MAX_ACTUATORS;
            m.max_harmonics = AVC_MAX_HARMONICS;
            m.max_table_points = AVC_MAX_TABLE_POINTS;
            m.max_payload = AVC_LINK_MAX_PAYLOAD;
            m.serial = id_.serial;
            respond(f, AVC_LINK_OK, &m, sizeof(m));
            return;
        }
        case AVC_CMD_GET_CONFIG: {
            if (!expect(0)) return;
            avc_msg_config_t m{};
            m.board = board_;
            m.controller = p_.controller->configured() ? p_.controller->config() : default_config();
            m.flags = p_.controller->configured() ? 1u : 0u;
            respond(f, AVC_LINK_OK, &m, sizeof(m));
            return;
        }
        case AVC_CMD_SET_CONFIG:
            if (expect(sizeof(avc_msg_config_t))) cmd_set_config(f);
            return;
        case AVC_CMD_TABLE_WRITE:
            cmd_table_write(f);
            return;
        case AVC_CMD_TABLE_READ:
            if (expect(sizeof(avc_msg_table_read_t))) cmd_table_read(f);
            return;
        case AVC_CMD_SET_RPM: {
            if (!expect(sizeof(avc_msg_rpm_t))) return;
            avc_msg_rpm_t m;
            memcpy(&m, f.payload, sizeof(m));
            if (!(m.rpm >= 0.0f && m.rpm < 100000.0f)) {
                respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "rpm");
                return;
            }
            if (m.gear != gear_) {
                uint32_t bits;
                memcpy(&bits, &m.rpm, sizeof(bits));
                gear_ = m.gear;
                log_event(AVC_EVENT_RPM, bits, &m, sizeof(m));
            }
            rpm_ = m.rpm;
            p_.loop->post_rpm(m.rpm);
            respond(f, AVC_LINK_OK, nullptr, 0);
            return;
        }
        case AVC_CMD_CONTROL: {
            if (!expect(sizeof(avc_msg_control_t))) return;
            avc_msg_control_t m;
            memcpy(&m, f.payload, sizeof(m));
            if (m.action == AVC_CONTROL_START) {
                if (!p_.controller->configured()) {
                    respond_error(f, AVC_LINK_ERR_STATE, 0, -1, "controller not configured");
                    return;
                }
                if (p_.identifier->state() == AVC_IDENT_RUNNING) {
                    respond_error(f, AVC_LINK_ERR_STATE, 0, -1, "identification running");
                    return;
                }
                p_.loop->post_action(SampleLoop::kEnable);
                log_event(AVC_EVENT_START, 0, nullptr, 0);
            } else if (m.action == AVC_CONTROL_STOP) {
                p_.identifier->abort();
                p_.loop->post_action(SampleLoop::kDisable);
                log_event(AVC_EVENT_STOP, 0, nullptr, 0);
            } else if (m.action == AVC_CONTROL_CLEAR_FAULTS) {
                p_.loop->post_action(SampleLoop::kClearFaults);
                last_faults_ = 0;
            } else {
                respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "action");
                return;
            }
            respond(f, AVC_LINK_OK, nullptr, 0);
            return;
        }
        case AVC_CMD_STREAM:
            if (expect(sizeof(avc_msg_stream_t))) cmd_stream(f);
            return;
        case AVC_CMD_IDENT_START:
            if (expect(sizeof(avc_msg_ident_t))) cmd_ident_start(f);
            return;
        case AVC_CMD_IDENT_STATUS: {
            if (!expect(0)) return;
            const avc_msg_ident_status_t st = ident_status();
            respond(f, AVC_LINK_OK, &st, sizeof(st));
            return;
        }
        case AVC_CMD_STATUS: {
            if (!expect(0)) return;
            avc_msg_status_t st;
            status(&st);
            respond(f, AVC_LINK_OK, &st, sizeof(st));
            return;
        }
        case AVC_CMD_LOG_START:
            if (expect(sizeof(avc_msg_log_start_t))) cmd_log_start(f);
            return;
        case AVC_CMD_LOG_STOP:
            if (!expect(0)) return;
            if (!log_.is_open()) {
                respond_error(f, AVC_LINK_ERR_STATE, 0, -1, "no log is recording");
                return;
            }
            log_close();
            respond(f, log_failures_ == 0 ? AVC_LINK_OK : AVC_LINK_ERR_FILE, nullptr, 0);
            return;
        case AVC_CMD_LOG_LIST:
            if (expect(sizeof(avc_msg_log_list_t))) cmd_log_list(f);
            return;
        case AVC_CMD_LOG_READ:
            if (expect(sizeof(avc_msg_log_read_t))) cmd_log_read(f);
            return;
        case AVC_CMD_LOG_DELETE:
            if (expect(sizeof(avc_msg_log_name_t))) cmd_log_delete(f);
            return;
        case AVC_CMD_RESET_COUNTERS:
            if (!expect(0)) return;
            link_ = avc_link_counters_t{};
            bad_frames_ = 0;
            respond(f, AVC_LINK_OK, nullptr, 0);
            return;
        default:
            ++link_.rx_unknown_commands;
            respond(f, AVC_LINK_ERR_UNKNOWN_COMMAND, nullptr, 0);
            return;
    }
}

// ---------------------------------------------------------------- commands

void Device::cmd_set_config(const Frame& f) {
    avc_msg_config_t m;
    memcpy(&m, f.payload, sizeof(m));
    const char* field = nullptr;
    if (!validate_board_config(m.board, &field)) {
        respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, field);
        return;
    }
    const bool board_changes = memcmp(&m.board, &board_, sizeof(board_)) != 0;
    const bool busy = p_.identifier->state() == AVC_IDENT_RUNNING ||
                      (p_.controller->configured() && p_.controller->state() != AVC_STATE_IDLE &&
                       p_.controller->state() != AVC_STATE_FAULTED);
    if (board_changes && (busy || log_.is_open())) {
        respond_error(f, AVC_LINK_ERR_STATE, 0, -1, "board settings change only while stopped and not logging");
        return;
    }
    const bool board_only = (m.flags & AVC_SET_CONFIG_BOARD_ONLY) != 0;
    if (board_only) {
        if (p_.controller->configured() && p_.controller->config().fs_hz != m.board.fs_hz) {
            respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "board.fs_hz differs from the configured controller's fs_hz");
            return;
        }
        if (p_.controller->configured() && p_.controller->config().n_sensors > m.board.n_sensors) {
            respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "board.n_sensors is below the configured controller's");
            return;
        }
    } else {
        if (m.controller.fs_hz != m.board.fs_hz) {
            respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "controller.fs_hz differs from board.fs_hz");
            return;
        }
        if (m.controller.n_sensors > m.board.n_sensors) {
            respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "controller.n_sensors exceeds board.n_sensors");
            return;
        }
        const avc_table_t path = buf_.secondary->view();
        const avc_table_t ratio = buf_.transmissibility->view();
        const bool use_ratio = (m.flags & AVC_SET_CONFIG_USE_TRANSMISSIBILITY) != 0;
        if (buf_.secondary->n_points > 0 &&
            (buf_.secondary->rows != m.controller.n_sensors || buf_.secondary->cols != m.controller.n_actuators)) {
            respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "staged secondary path shape differs from the configuration");
            return;
        }
        avc_error_t err{AVC_OK, -1, nullptr};
        const int32_t code = validate(m.controller, buf_.secondary->n_points > 0 ? &path : nullptr,
                                      use_ratio && buf_.transmissibility->n_points > 0 ? &ratio : nullptr, &err);
        if (code != AVC_OK) {
            respond_error(f, AVC_LINK_ERR_CONFIG, code, err.index, err.field);
            return;
        }
    }
    if (board_changes) {
        // Restart acquisition at the new rate and map; sample numbering continues.
        p_.board->stop_sampling();
        SampleRecord r;
        while (p_.queue->pop(r)) {
        }
        const avc_board_config_t previous = board_;
        if (!apply_board(m.board)) {
            // The timer cannot run at that rate: back to the settings that worked.
            apply_board(previous);
            respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "board.fs_hz: the sample timer cannot run at this rate");
            return;
        }
    }
    if (board_only) {
        respond(f, AVC_LINK_OK, nullptr, 0);
        return;
    }
    pending_ = Pending::kConfigure;
    pending_request_ = f.header;
    pending_config_ = m;
    // Hold V_DC of the new configuration while it is applied.
    p_.loop->request_hold(idle_code_of(m.controller), idle_code_of(m.controller));
}

// One staged table's storage, whichever kind.
struct StagedTable {
    float* freqs;
    float* re;
    float* im;
    uint16_t* n_points;
    uint8_t* rows;
    uint8_t* cols;
    int max_rows;
    int max_cols;
};

static bool staged_table(const DeviceBuffers& b, uint8_t table, StagedTable* out) {
    if (table == AVC_TABLE_SECONDARY) {
        PathTable& t = *b.secondary;
        *out = {t.freqs_hz, t.re, t.im, &t.n_points, &t.rows, &t.cols, AVC_MAX_SENSORS, AVC_MAX_ACTUATORS};
        return true;
    }
    if (table == AVC_TABLE_TRANSMISSIBILITY) {
        ScalarTable& t = *b.transmissibility;
        *out = {t.freqs_hz, t.re, t.im, &t.n_points, &t.rows, &t.cols, 1, 1};
        return true;
    }
    return false;
}

// New board settings into the sample loop (the timer is stopped), then the timer restarted.
bool Device::apply_board(const avc_board_config_t& board) {
    board_ = board;
    p_.loop->init(sample_loop_config(board_), *p_.adc, *p_.loop->dac_driver(), *p_.controller,
                  *p_.loop->clock_source(), *p_.queue);
    have_tick_ = false;  // sample numbering continues from the next record
    level_alpha_ = 1.0f / (0.1f * board_.fs_hz);
    return p_.board->start_sampling(board_.fs_hz);
}

void Device::cmd_table_write(const Frame& f) {
    const avc_frame_header_t& h = f.header;
    if (h.length < sizeof(avc_msg_table_chunk_t)) {
        ++link_.rx_length_errors;
        respond(f, AVC_LINK_ERR_LENGTH, nullptr, 0);
        return;
    }
    avc_msg_table_chunk_t c;
    memcpy(&c, f.payload, sizeof(c));
    if (p_.identifier->state() == AVC_IDENT_RUNNING) {
        respond_error(f, AVC_LINK_ERR_STATE, 0, -1, "identification running");
        return;
    }
    StagedTable t;
    if (!staged_table(buf_, c.table, &t)) return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "table");
    if (c.rows < 1 || c.rows > t.max_rows) return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "rows");
    if (c.cols < 1 || c.cols > t.max_cols) return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "cols");
    if (c.n_points < 1 || c.n_points > AVC_MAX_TABLE_POINTS) return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "n_points");
    if (c.count > AVC_TABLE_CHUNK_POINTS || c.first_point + c.count > c.n_points) {
        return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "first_point/count");
    }
    const uint32_t cells = static_cast<uint32_t>(c.rows) * c.cols;
    const uint32_t size = sizeof(c) + c.count * (1u + 2u * cells) * 4u;
    if (h.length != size) {
        ++link_.rx_length_errors;
        respond(f, AVC_LINK_ERR_LENGTH, nullptr, 0);
        return;
    }
    if (c.first_point == 0) {
        *t.n_points = 0;  // a new table: unusable until its last chunk arrives
    } else if (*t.rows != c.rows || *t.cols != c.cols) {
        return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "chunk shape differs from the table's first chunk");
    }
    const uint8_t* data = f.payload + sizeof(c);
    for (uint32_t k = 0; k < c.count; ++k) {
        const uint32_t point = c.first_point + k;
        const uint8_t* at = data + k * (1u + 2u * cells) * 4u;
        memcpy(&t.freqs[point], at, 4);
        for (uint32_t j = 0; j < cells; ++j) {
            memcpy(&t.re[point * cells + j], at + 4u + 8u * j, 4);
            memcpy(&t.im[point * cells + j], at + 8u + 8u * j, 4);
        }
    }
    *t.rows = c.rows;
    *t.cols = c.cols;
    // The table becomes usable (non-zero n_points) only with its last chunk.
    if (c.first_point + c.count == c.n_points) *t.n_points = c.n_points;
    respond(f, AVC_LINK_OK, nullptr, 0);
}

void Device::cmd_table_read(const Frame& f) {
    avc_msg_table_read_t r;
    memcpy(&r, f.payload, sizeof(r));
    StagedTable t;
    if (!staged_table(buf_, r.table, &t)) return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "table");
    if (r.table == AVC_TABLE_SECONDARY && p_.identifier->state() == AVC_IDENT_RUNNING) {
        return respond_error(f, AVC_LINK_ERR_STATE, 0, -1, "identification running");
    }
    const uint16_t n_points = *t.n_points;
    const uint8_t rows = *t.rows;
    const uint8_t cols = *t.cols;
    if (n_points == 0) return respond_error(f, AVC_LINK_ERR_NOT_FOUND, 0, -1, "table is empty");
    if (r.first_point >= n_points) return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "first_point");
    uint16_t count = r.count > AVC_TABLE_CHUNK_POINTS ? AVC_TABLE_CHUNK_POINTS : r.count;
    if (r.first_point + count > n_points) count = static_cast<uint16_t>(n_points - r.first_point);
    uint8_t out[AVC_LINK_MAX_PAYLOAD];
    avc_msg_table_chunk_t c{r.table, rows, cols, 0, n_points, r.first_point, count, 0};
    memcpy(out, &c, sizeof(c));
    const uint32_t cells = static_cast<uint32_t>(rows) * cols;
    uint8_t* w = out + sizeof(c);
    for (uint32_t k = 0; k < count; ++k) {
        const uint32_t point = r.first_point + k;
        memcpy(w, &t.freqs[point], 4);
        w += 4;
        for (uint32_t j = 0; j < cells; ++j) {
            memcpy(w, &t.re[point * cells + j], 4);
            memcpy(w + 4, &t.im[point * cells + j], 4);
            w += 8;
        }
    }
    respond(f, AVC_LINK_OK, out, static_cast<uint32_t>(w - out));
}

void Device::cmd_stream(const Frame& f) {
    avc_msg_stream_t m;
    memcpy(&m, f.payload, sizeof(m));
    const uint32_t valid = AVC_STREAM_ADC_MASK | (3u << AVC_STREAM_DAC_SHIFT);
    if ((m.channel_mask & ~valid) != 0) return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "channel_mask");
    if (m.decimation < 1 || m.decimation > 1000) return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "decimation");
    stream_flush();
    stream_mask_ = m.channel_mask;
    stream_decimation_ = m.decimation;
    stream_channels_ = static_cast<uint8_t>(popcount(m.channel_mask));
    const uint32_t fit = stream_channels_ > 0 ? (sizeof(stream_values_) / 2u) / stream_channels_ : 0u;
    stream_capacity_ = static_cast<uint16_t>(m.max_samples > 0 && m.max_samples < fit ? m.max_samples : fit);
    stream_fill_ = 0;
    respond(f, AVC_LINK_OK, nullptr, 0);
}

void Device::cmd_ident_start(const Frame& f) {
    avc_msg_ident_t m;
    memcpy(&m, f.payload, sizeof(m));
    if (p_.controller->configured() && p_.controller->state() != AVC_STATE_IDLE &&
        p_.controller->state() != AVC_STATE_FAULTED) {
        return respond_error(f, AVC_LINK_ERR_STATE, 0, -1, "stop control before identifying");
    }
    const char* field = "request";
    const uint8_t code = p_.identifier->start(m, board_.n_sensors, board_.fs_hz, *buf_.secondary, &field);
    if (code != AVC_LINK_OK) return respond_error(f, code, 0, -1, field);
    ident_apply_ = m.apply != 0;
    ident_apply_result_ = 0;
    last_ident_state_ = AVC_IDENT_RUNNING;
    log_event(AVC_EVENT_IDENT_START, m.actuator, &m, sizeof(m));
    respond(f, AVC_LINK_OK, nullptr, 0);
}

void Device::cmd_log_start(const Frame& f) {
    avc_msg_log_start_t m;
    memcpy(&m, f.payload, sizeof(m));
    if (!valid_name(m.name)) return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "name");
    if (log_.is_open()) return respond_error(f, AVC_LINK_ERR_STATE, 0, -1, "a log is already recording");
    if (!log_open(m.name, m.preallocate_bytes > 0 ? m.preallocate_bytes : kLogPreallocateDefault)) {
        return respond_error(f, AVC_LINK_ERR_FILE, 0, -1, "cannot create the file");
    }
    respond(f, AVC_LINK_OK, nullptr, 0);
}

void Device::cmd_log_list(const Frame& f) {
    avc_msg_log_list_t m;
    memcpy(&m, f.payload, sizeof(m));
    avc_msg_log_entry_t e{};
    uint32_t total = 0;
    char name[AVC_NAME_SIZE];
    uint32_t size = 0;
    while (total < 65535u && p_.store->entry(total, name, sizeof(name), &size)) {
        if (total == m.index) {
            copy_name(e.name, name, sizeof(e.name));
            e.size = size;
        }
        ++total;
    }
    if (m.index >= total) return respond_error(f, AVC_LINK_ERR_NOT_FOUND, 0, m.index, "index");
    e.index = m.index;
    e.total = static_cast<uint16_t>(total);
    respond(f, AVC_LINK_OK, &e, sizeof(e));
}

void Device::cmd_log_read(const Frame& f) {
    avc_msg_log_read_t m;
    memcpy(&m, f.payload, sizeof(m));
    if (!valid_name(m.name)) return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "name");
    if (log_.is_open() && strcmp(m.name, log_name_) == 0) {
        return respond_error(f, AVC_LINK_ERR_STATE, 0, -1, "the log is still recording");
    }
    if (read_handle_ < 0 || strcmp(read_name_, m.name) != 0) {
        if (read_handle_ >= 0) p_.store->close(read_handle_);
        read_handle_ = p_.store->open(m.name, false);
        read_offset_ = 0;
        if (read_handle_ < 0) return respond_error(f, AVC_LINK_ERR_NOT_FOUND, 0, -1, "name");
        copy_name(read_name_, m.name, sizeof(read_name_));
    }
    if (m.offset != read_offset_ && !p_.store->seek(read_handle_, m.offset)) {
        return respond_error(f, AVC_LINK_ERR_FILE, 0, -1, "offset");
    }
    uint8_t out[AVC_LINK_MAX_PAYLOAD];
    const uint32_t room = AVC_LINK_MAX_PAYLOAD - sizeof(m);
    const uint32_t want = m.count < room ? m.count : room;
    const int32_t n = p_.store->read(read_handle_, out + sizeof(m), want);
    if (n < 0) return respond_error(f, AVC_LINK_ERR_FILE, 0, -1, "read");
    read_offset_ = m.offset + static_cast<uint32_t>(n);
    m.count = static_cast<uint16_t>(n);
    memcpy(out, &m, sizeof(m));
    respond(f, AVC_LINK_OK, out, sizeof(m) + static_cast<uint32_t>(n));
}

void Device::cmd_log_delete(const Frame& f) {
    avc_msg_log_name_t m;
    memcpy(&m, f.payload, sizeof(m));
    if (!valid_name(m.name)) return respond_error(f, AVC_LINK_ERR_RANGE, 0, -1, "name");
    if (log_.is_open() && strcmp(m.name, log_name_) == 0) {
        return respond_error(f, AVC_LINK_ERR_STATE, 0, -1, "the log is still recording");
    }
    if (read_handle_ >= 0 && strcmp(read_name_, m.name) == 0) {
        p_.store->close(read_handle_);
        read_handle_ = -1;
    }
    if (!p_.store->remove(m.name)) return respond_error(f, AVC_LINK_ERR_NOT_FOUND, 0, -1, "name");
    respond(f, AVC_LINK_OK, nullptr, 0);
}

// ---------------------------------------------------------------- pending changes

uint16_t Device::idle_code() const { return idle_code_of(p_.controller->config()); }

uint16_t Device::idle_code_of(const avc_config_t& c) {
    float code = c.v_dc / c.amp_gain / c.dac_vref * 4096.0f + 0.5f;
    if (!(code >= 0.0f)) code = 0.0f;
    if (code > 4095.0f) code = 4095.0f;
    return static_cast<uint16_t>(code);
}

void Device::apply_pending() {
    if (pending_ == Pending::kNone || !p_.loop->held()) return;
    const Frame request{pending_request_, nullptr, 0};
    if (pending_ == Pending::kConfigure) {
        const avc_table_t path = buf_.secondary->view();
        const avc_table_t ratio = buf_.transmissibility->view();
        const bool use_ratio = (pending_config_.flags & AVC_SET_CONFIG_USE_TRANSMISSIBILITY) != 0;
        avc_error_t err{AVC_OK, -1, nullptr};
        const int32_t code = p_.controller->configure(pending_config_.controller,
                                                      buf_.secondary->n_points > 0 ? &path : nullptr,
                                                      use_ratio && buf_.transmissibility->n_points > 0 ? &ratio : nullptr,
                                                      &err);
        p_.loop->release_hold();
        pending_ = Pending::kNone;
        last_faults_ = 0;
        if (code != AVC_OK) {
            respond_error(request, AVC_LINK_ERR_CONFIG, code, err.index, err.field);
            return;
        }
        if (rpm_ > 0.0f) p_.loop->post_rpm(rpm_);
        avc_msg_config_t applied = pending_config_;
        applied.board = board_;
        log_event(AVC_EVENT_CONFIG, 0, &applied, sizeof(applied));
        respond(request, AVC_LINK_OK, nullptr, 0);
    } else if (pending_ == Pending::kSetPath) {
        const avc_table_t path = buf_.secondary->view();
        avc_error_t err{AVC_OK, -1, nullptr};
        const int32_t code = p_.controller->set_secondary_path(path, &err);
        p_.loop->release_hold();
        pending_ = Pending::kNone;
        ident_apply_result_ = static_cast<int16_t>(code == AVC_OK ? 1 : -code);
    }
}

avc_msg_ident_status_t Device::ident_status() const {
    avc_msg_ident_status_t st = p_.identifier->status();
    st.apply_result = ident_apply_result_;
    return st;
}

// ---------------------------------------------------------------- data path

void Device::drain_ring() {
    SampleRecord r;
    while (p_.queue->pop(r)) {
        if (!have_tick_) {
            have_tick_ = true;
            next_tick_ = r.tick;
        }
        const uint32_t gap = r.tick - next_tick_;
        if (gap != 0 && gap < 0x80000000u) {
            // The ring overflowed: these samples never reached the main loop.
            log_dropout(next_sample_, gap, 1);
            stream_dropped_ += gap;
            stream_flush();
            next_sample_ += gap;
        }
        next_tick_ = r.tick + 1u;
        on_record(r, next_sample_);
        ++next_sample_;
    }
}

void Device::on_record(const SampleRecord& r, uint64_t sample) {
    // Sensor levels for the status, from the same codes and bias the sample loop used.
    const float volts_per_code = board_.adc_vref_v / 4096.0f;
    for (int s = 0; s < board_.n_sensors; ++s) {
        const float v = (static_cast<float>(r.adc[board_.sensor_channel[s]]) + 0.5f) * volts_per_code - p_.loop->bias_v(s);
        level_v2_[s] += level_alpha_ * (v * v - level_v2_[s]);
    }
    if (log_.is_open()) {
        if (block_fill_ == 0) block_first_ = sample;
        const uint32_t n_adc = board_.adc_channels;
        for (uint32_t c = 0; c < n_adc; ++c) block_adc_[block_fill_ * n_adc + c] = r.adc[c];
        block_dac_[block_fill_ * 2] = r.dac[0];
        block_dac_[block_fill_ * 2 + 1] = r.dac[1];
        block_bad_[block_fill_] = r.bad_channels;
        last_state_ = r.controller_state;
        if (++block_fill_ >= board_.log_block_samples) log_block_flush();
    }
    if (stream_channels_ > 0 && (sample % stream_decimation_) == 0) {
        if (stream_fill_ == 0) {
            stream_first_tick_ = r.tick;
        }
        uint16_t* v = stream_values_ + stream_fill_ * stream_channels_;
        for (int c = 0; c < 8; ++c) {
            if (stream_mask_ & (1u << c)) *v++ = r.adc[c];
        }
        for (int a = 0; a < AVC_MAX_ACTUATORS; ++a) {
            if (stream_mask_ & (1u << (AVC_STREAM_DAC_SHIFT + a))) *v++ = r.dac[a];
        }
        if (++stream_fill_ >= stream_capacity_) stream_flush();
    }
    if (stream_fill_ > 0 && r.tick - stream_first_tick_ >= kStreamMaxAgeTicks * stream_decimation_) stream_flush();
}

void Device::stream_flush() {
    if (stream_fill_ == 0) return;
    uint8_t out[AVC_LINK_MAX_PAYLOAD];
    avc_msg_stream_data_t h{stream_first_tick_, stream_fill_, stream_decimation_, stream_mask_,
                            p_.queue->dropped(), stream_dropped_};
    const uint32_t values = static_cast<uint32_t>(stream_fill_) * stream_channels_ * 2u;
    memcpy(out, &h, sizeof(h));
    memcpy(out + sizeof(h), stream_values_, values);
    if (!send(AVC_KIND_STREAM, AVC_CMD_STREAM_DATA, 0, 0, out, sizeof(h) + values, kReserveForResponses)) {
        stream_dropped_ += stream_fill_;
    }
    stream_fill_ = 0;
}

// A dropout not yet in the file: write it now if the buffer has room.
bool Device::flush_dropout() {
    if (dropout_count_ == 0) return true;
    avc_log_dropout_t d{dropout_first_, dropout_count_, dropout_reason_};
    LogPart part{&d, sizeof(d)};
    if (!log_.append(AVC_LOG_DROPOUT, &part, 1)) return false;
    dropout_count_ = 0;
    return true;
}

// Samples [first, first + count) will not be in the file. Consecutive losses merge into
// one record; a loss always follows the samples before it, so the range stays exact.
void Device::note_dropout(uint64_t first, uint32_t count, uint32_t reason) {
    log_dropped_ += count;
    if (dropout_count_ > 0 && dropout_first_ + dropout_count_ == first) {
        dropout_count_ += count;
        return;
    }
    flush_dropout();
    if (dropout_count_ > 0) {
        dropout_count_ = static_cast<uint32_t>(first + count - dropout_first_);
        return;
    }
    dropout_first_ = first;
    dropout_count_ = count;
    dropout_reason_ = reason;
}

void Device::log_dropout(uint64_t first, uint32_t count, uint32_t reason) {
    if (!log_.is_open()) return;
    log_block_flush();
    note_dropout(first, count, reason);
    flush_dropout();
}

void Device::log_block_flush() {
    if (block_fill_ == 0 || !log_.is_open()) return;
    const uint32_t n = block_fill_;
    block_fill_ = 0;
    // A dropout still waiting for room goes first, so records stay in sample order.
    if (!flush_dropout()) {
        note_dropout(block_first_, n, 2);
        return;
    }
    avc_log_data_t h{};
    h.first_sample = block_first_;
    h.block = blocks_;
    h.n_samples = static_cast<uint16_t>(n);
    h.n_adc = board_.adc_channels;
    h.n_dac = AVC_MAX_ACTUATORS;
    h.rpm = rpm_;
    avc_status_t cs;
    p_.controller->status(&cs);
    h.faults = cs.faults;
    h.state = last_state_;
    h.gear = gear_;
    const bool configured = p_.controller->configured();
    h.n_actuators = configured ? static_cast<uint8_t>(p_.controller->config().n_actuators) : 0;
    h.n_harmonics = configured ? static_cast<uint8_t>(p_.controller->config().n_harmonics) : 0;
    float coefficients[AVC_MAX_ACTUATORS * AVC_MAX_HARMONICS * 2];
    // Read while the interrupt may update them: each float is whole, the set is at most
    // one sample apart (logging only).
    if (configured) p_.controller->coefficients(coefficients);
    const uint32_t bad_bytes = (n + 3u) & ~3u;
    for (uint32_t i = n; i < bad_bytes; ++i) block_bad_[i] = 0;
    const LogPart parts[5] = {
        {&h, sizeof(h)},
        {block_adc_, n * h.n_adc * 2u},
        {block_dac_, n * h.n_dac * 2u},
        {block_bad_, bad_bytes},
        {coefficients, static_cast<uint32_t>(h.n_actuators) * h.n_harmonics * 8u},
    };
    if (!log_.append(AVC_LOG_DATA, parts, 5)) {
        note_dropout(block_first_, n, 2);  // buffer full: the card is behind
        return;
    }
    logged_samples_ += n;
    ++blocks_;
    if (blocks_ % board_.log_sync_blocks == 0) {
        avc_log_sync_t sync{block_first_ + n, blocks_, p_.board->uptime_ms()};
        LogPart part{&sync, sizeof(sync)};
        log_.append(AVC_LOG_SYNC, &part, 1);
    }
}

void Device::log_event(uint16_t code, uint32_t value, const void* data, uint32_t size) {
    if (!log_.is_open()) return;
    log_block_flush();  // events sit between the blocks they separate
    avc_log_event_t e{next_sample_, code, 0, value};
    const LogPart parts[2] = {{&e, sizeof(e)}, {data, size}};
    if (!log_.append(AVC_LOG_EVENT, parts, size > 0 ? 2 : 1)) ++log_failures_;
}

bool Device::log_open(const char* name, uint32_t preallocate) {
    if (!log_.open(name, preallocate)) {
        log_state_ = AVC_LOG_FAILED;
        return false;
    }
    copy_name(log_name_, name, sizeof(log_name_));
    block_fill_ = 0;
    blocks_ = 0;
    log_dropped_ = 0;
    dropout_count_ = 0;
    logged_samples_ = 0;
    log_failures_ = 0;
    avc_log_file_header_t h{};
    h.format_major = AVC_LOG_FORMAT_MAJOR;
    h.format_minor = AVC_LOG_FORMAT_MINOR;
    h.firmware_version = (AVC_FIRMWARE_VERSION_MAJOR << 16) | (AVC_FIRMWARE_VERSION_MINOR << 8) |
                         AVC_FIRMWARE_VERSION_PATCH;
    copy_name(h.firmware, id_.firmware, sizeof(h.firmware));
    copy_name(h.build, id_.build, sizeof(h.build));
    copy_name(h.board_name, id_.board, sizeof(h.board_name));
    h.start_sample = next_sample_;
    h.adc_volts_per_code = board_.adc_vref_v / 4096.0f;
    const bool configured = p_.controller->configured();
    const avc_config_t cc = configured ? p_.controller->config() : default_config();
    h.dac_volts_per_code = cc.dac_vref / 4096.0f;
    h.config_size = sizeof(avc_config_t);
    h.controller_configured = configured ? 1u : 0u;
    copy_name(h.units, "adc,dac: codes (x volts_per_code = V); rpm: 1/min; coef: amp V", sizeof(h.units));
    h.board = board_;
    h.controller = cc;
    LogPart part{&h, sizeof(h)};
    log_.append(AVC_LOG_FILE_HEADER, &part, 1);
    log_state_ = AVC_LOG_RECORDING;
    log_event(AVC_EVENT_LOG_START, 0, nullptr, 0);
    return true;
}

void Device::log_close() {
    if (!log_.is_open()) return;
    log_block_flush();
    flush_dropout();
    avc_log_end_t e{logged_samples_, blocks_, log_dropped_};
    LogPart part{&e, sizeof(e)};
    log_.append(AVC_LOG_END, &part, 1);
    if (!log_.close()) ++log_failures_;
    log_state_ = log_failures_ == 0 ? AVC_LOG_IDLE : AVC_LOG_FAILED;
}

// ---------------------------------------------------------------- main loop

void Device::watch_events() {
    avc_status_t cs;
    p_.controller->status(&cs);
    const uint32_t fresh = cs.faults & ~last_faults_;
    if (fresh != 0) {
        avc_msg_fault_event_t ev{next_sample_, cs.faults, cs.state};
        send(AVC_KIND_EVENT, AVC_CMD_EVENT_FAULT, 0, 0, &ev, sizeof(ev), 0);
        log_event(AVC_EVENT_FAULT, cs.faults, nullptr, 0);
    }
    last_faults_ = cs.faults;
    const uint8_t ident = p_.identifier->state();
    if (ident != last_ident_state_) {
        last_ident_state_ = ident;
        if (ident == AVC_IDENT_DONE || ident == AVC_IDENT_ABORTED) {
            const bool fits = p_.controller->configured() && buf_.secondary->rows == p_.controller->config().n_sensors &&
                              buf_.secondary->cols == p_.controller->config().n_actuators;
            if (ident == AVC_IDENT_DONE && ident_apply_) {
                if (fits && pending_ == Pending::kNone) {
                    pending_ = Pending::kSetPath;
                    p_.loop->request_hold(idle_code(), idle_code());
                } else {
                    ident_apply_result_ = AVC_IDENT_APPLY_NO_CONTROLLER;
                }
            }
            const avc_msg_ident_status_t st = ident_status();
            send(AVC_KIND_EVENT, AVC_CMD_EVENT_IDENT_DONE, 0, 0, &st, sizeof(st), 0);
            log_event(AVC_EVENT_IDENT_DONE, ident, &st, sizeof(st));
        }
    }
}

void Device::poll() {
    receive();
    apply_pending();
    drain_ring();
    watch_events();
    if (log_.is_open()) log_.service(kSectorsPerPoll);
    flush();
}

void Device::shutdown() {
    drain_ring();
    log_close();
    stream_flush();
    flush();
}

void Device::status(avc_msg_status_t* out) const {
    avc_msg_status_t& st = *out;
    st = avc_msg_status_t{};
    p_.controller->status(&st.controller);
    const SampleLoopStatus& ls = p_.loop->status();
    st.samples = ls.samples;
    st.missed_ticks = ls.missed_ticks;
    st.late_samples = ls.late_samples;
    st.last_cycles = ls.last_cycles;
    st.max_cycles = ls.max_cycles;
    const float budget = static_cast<float>(p_.loop->budget_cycles());
    st.load = ls.samples > 0 && budget > 0.0f
                  ? static_cast<float>(static_cast<double>(ls.total_cycles) / static_cast<double>(ls.samples)) / budget
                  : 0.0f;
    st.flagged_samples = ls.flagged_samples;
    st.adc_id_errors = p_.adc->id_errors();
    st.dac_shutdowns = ls.dac_shutdowns;
    st.ring_dropped = p_.queue->dropped();
    st.stream_dropped = stream_dropped_;
    st.link = link_;
    st.log_state = log_.is_open() ? AVC_LOG_RECORDING : log_state_;
    st.log_records = log_.records();
    st.log_bytes = log_.bytes_written();
    st.log_dropouts = log_dropped_;
    st.log_write_errors = log_.write_errors() + log_failures_;
    st.rpm = rpm_;
    st.gear = gear_;
    st.configured = p_.controller->configured() ? 1u : 0u;
    st.ident = ident_status();
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) {
        st.bias_v[s] = p_.loop->bias_v(s);
        st.level_v2[s] = s < board_.n_sensors ? level_v2_[s] : 0.0f;
    }
}

}  // namespace avc
