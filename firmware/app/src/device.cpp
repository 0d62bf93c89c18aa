#include "avc/app/device.hpp"

#include <math.h>
#include <string.h>

#include "avc/app/names.hpp"

namespace avc {

namespace {

constexpr uint32_t kLogPreallocateDefault = 64u * 1024u * 1024u;
constexpr uint32_t kSectorsPerPoll = 8;
constexpr float kMaxRpm = AVC_MAX_RPM;  // gearbox input speed

static_assert(sizeof(avc_board_config_t) % 4 == 0, "board config layout");
static_assert(sizeof(avc_msg_status_t) % 8 == 0, "status layout");
static_assert(sizeof(avc_msg_config_t) <= AVC_LINK_MAX_PAYLOAD, "config fits a frame");
static_assert(sizeof(avc_msg_status_t) <= AVC_LINK_MAX_PAYLOAD, "status fits a frame");
static_assert(sizeof(avc_msg_config_error_t) == 144, "error layout");

// A request's name field: NUL-terminated inside the field, a plain non-empty name.
bool valid_name(const char* name) {
    const void* end = memchr(name, 0, AVC_NAME_SIZE);
    if (end == nullptr || name[0] == '\0') return false;
    for (const char* c = name; *c != '\0'; ++c) {
        if (*c == '/' || *c == '\\' || static_cast<unsigned char>(*c) < 0x20) return false;
    }
    return strcmp(name, ".") != 0 && strcmp(name, "..") != 0;
}

DeviceError name_error() {
    DeviceError e = field_error("name", "a plain file name of 1 to 31 characters");
    e.section = "log";
    return e;
}

DeviceError in_section(DeviceError e, const char* section) {
    e.section = section;
    return e;
}

// 32-bit mix (the finaliser of MurmurHash3): spreads a few changing bits over all 32.
uint32_t mix32(uint32_t x) {
    x ^= x >> 16;
    x *= 0x85EBCA6Bu;
    x ^= x >> 13;
    x *= 0xC2B2AE35u;
    x ^= x >> 16;
    return x;
}

uint32_t firmware_version() {
    return (AVC_FIRMWARE_VERSION_MAJOR << 16) | (AVC_FIRMWARE_VERSION_MINOR << 8) | AVC_FIRMWARE_VERSION_PATCH;
}

}  // namespace

bool Device::init(const DeviceParts& parts, const DeviceBuffers& buffers, const DeviceIdentity& identity,
                  const avc_board_config_t& board) {
    p_ = parts;
    id_ = identity;
    board_ = board;
    const bool link_fits = link_.init(*p_.link, buffers.tx_buffer, buffers.tx_capacity);
    stream_.init(link_, *p_.queue, *p_.controller);
    log_.init(*p_.store, buffers.log_buffer, buffers.log_capacity,
              LogIdentity{id_.firmware, id_.build, id_.board, firmware_version()}, *p_.loop, *p_.controller);
    log_.set_board(board_);
    tables_.init(*buffers.secondary, *buffers.transmissibility);
    p_.loop->attach_identifier(p_.identifier);
    // The host is the default source, which needs no hardware; a board whose settings
    // name another source starts it here.
    const char* field = nullptr;
    bool speed_ok = p_.speed->init(board_.speed, board_.gearbox, p_.speed_inputs, &field);
    if (!speed_ok) {
        avc_board_config_t host = board_;
        host.speed.source = AVC_SPEED_HOST;
        p_.speed->init(host.speed, host.gearbox, p_.speed_inputs, &field);
        board_ = host;
    }
    p_.loop->attach_speed(p_.speed);
    level_alpha_ = 1.0f / (0.1f * board_.fs_hz);  // the loop was started by the board layer
    meter_.init(board_.fs_hz, 0.1f, board_.n_sensors);
    return link_fits && speed_ok;
}

bool Device::expect(const Frame& f, uint32_t size) {
    if (f.header.length == size) return true;
    link_.note_length_error();
    link_.answer(LinkServer::id_of(f), AVC_LINK_ERR_LENGTH, nullptr, 0);
    return false;
}

void Device::on_request(const Frame& f) {
    const avc_frame_header_t& h = f.header;
    const bool changes_controller = h.command == AVC_CMD_SET_CONFIG || h.command == AVC_CMD_CONTROL ||
                                    h.command == AVC_CMD_IDENT_START || h.command == AVC_CMD_TABLE_WRITE;
    if (pending_ != Pending::kNone && changes_controller) {
        link_.answer_error(LinkServer::id_of(f), AVC_LINK_ERR_BUSY,
                           field_error("request", "a configuration is still being applied; retry"));
        return;
    }
    switch (h.command) {
        case AVC_CMD_IDENTIFY: return cmd_identify(f);
        case AVC_CMD_GET_CONFIG: return cmd_get_config(f);
        case AVC_CMD_SET_CONFIG: return cmd_set_config(f);
        case AVC_CMD_TABLE_WRITE: return cmd_table_write(f);
        case AVC_CMD_TABLE_READ: return cmd_table_read(f);
        case AVC_CMD_SET_RPM: return cmd_set_rpm(f);
        case AVC_CMD_CONTROL: return cmd_control(f);
        case AVC_CMD_STREAM: return cmd_stream(f);
        case AVC_CMD_IDENT_START: return cmd_ident_start(f);
        case AVC_CMD_IDENT_STATUS: {
            if (!expect(f, 0)) return;
            const avc_msg_ident_status_t st = ident_status();
            return ok(f, &st, sizeof(st));
        }
        case AVC_CMD_STATUS: {
            if (!expect(f, 0)) return;
            avc_msg_status_t st;
            status(&st);
            return ok(f, &st, sizeof(st));
        }
        case AVC_CMD_LOG_START: return cmd_log_start(f);
        case AVC_CMD_LOG_STOP: return cmd_log_stop(f);
        case AVC_CMD_LOG_LIST: return cmd_log_list(f);
        case AVC_CMD_LOG_READ: return cmd_log_read(f);
        case AVC_CMD_LOG_DELETE: return cmd_log_delete(f);
        case AVC_CMD_RESET_COUNTERS:
            if (!expect(f, 0)) return;
            link_.reset_counters();
            return ok(f);
        default:
            link_.note_unknown_command();
            link_.answer(LinkServer::id_of(f), AVC_LINK_ERR_UNKNOWN_COMMAND, nullptr, 0);
            return;
    }
}

// ---------------------------------------------------------------- commands

void Device::cmd_identify(const Frame& f) {
    if (!expect(f, 0)) return;
    avc_msg_identity_t m{};
    m.protocol_version = AVC_PROTOCOL_VERSION;
    m.firmware_version = firmware_version();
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
    ok(f, &m, sizeof(m));
}

void Device::cmd_get_config(const Frame& f) {
    if (!expect(f, 0)) return;
    avc_msg_config_t m{};
    m.board = board_;
    m.controller = p_.controller->configured() ? p_.controller->config() : default_config();
    m.flags = p_.controller->configured() ? 1u : 0u;
    ok(f, &m, sizeof(m));
}

void Device::cmd_set_config(const Frame& f) {
    if (!set_config(f)) discard_new_tables();
}

// A refused configuration leaves no table behind for a later one: each table written over
// the link since the last applied configuration is dropped, so no later SET_CONFIG can take
// a table its user saw refused (the running controller keeps its own copy; the table is
// sent again). A table the board's identification measured is its own and stays.
void Device::discard_new_tables() {
    for (uint8_t t = 0; t < 2; ++t) {
        if (!table_sent_since_applied_[t]) continue;
        tables_.discard(t);
        table_sent_since_applied_[t] = false;
    }
}

bool Device::set_config(const Frame& f) {
    if (!expect(f, sizeof(avc_msg_config_t))) return false;
    avc_msg_config_t m;
    memcpy(&m, f.payload, sizeof(m));
    DeviceError e;
    if (p_.identifier->state() == AVC_IDENT_RUNNING) {
        // Its table is being written: a configuration would take half of it.
        return refuse(f, AVC_LINK_ERR_STATE, field_error("secondary_path", "an identification is writing the "
                                                                           "staged table: wait or abort it"));
    }
    if (!validate_board_config(m.board, &e)) return refuse(f, AVC_LINK_ERR_RANGE, e);
    if (m.board.fs_hz != board_.fs_hz) {
        if (const char* why = p_.board->sample_rate_problem(m.board.fs_hz)) {
            return refuse(f, AVC_LINK_ERR_RANGE, in_section(field_error("fs_hz", why), "board"));
        }
    }
    // One gearbox description: the board's. The controller's copy is filled from it.
    m.controller.gearbox = m.board.gearbox;
    const bool board_changes = memcmp(&m.board, &board_, sizeof(board_)) != 0;
    const bool busy = p_.controller->configured() && p_.controller->state() != AVC_STATE_IDLE &&
                      p_.controller->state() != AVC_STATE_FAULTED;
    if (board_changes && (busy || log_.is_open())) {
        return refuse(f, AVC_LINK_ERR_STATE,
                     field_error("board", "board settings change only while control is stopped and no log records"));
    }
    const bool board_only = (m.flags & AVC_SET_CONFIG_BOARD_ONLY) != 0;
    const avc_config_t& running = p_.controller->config();
    if (board_only) {
        if (p_.controller->configured() && running.fs_hz != m.board.fs_hz) {
            return refuse(f, AVC_LINK_ERR_RANGE,
                         in_section(field_error("fs_hz", "differs from the configured controller's fs_hz"), "board"));
        }
        if (p_.controller->configured() &&
            memcmp(&running.gearbox, &m.board.gearbox, sizeof(running.gearbox)) != 0) {
            return refuse(f, AVC_LINK_ERR_STATE,
                         in_section(field_error("gearbox", "differs from the controller's: send its configuration too"),
                                    "board"));
        }
        if (p_.controller->configured() && m.board.bus_pipeline != board_.bus_pipeline) {
            // Two samples of loop latency more or less under the same table: its phase
            // would be wrong by 2 w T at every harmonic.
            return refuse(f, AVC_LINK_ERR_STATE,
                         in_section(field_error("bus_pipeline", "moves the configured table's loop delay: send it "
                                                                "with a table measured so"),
                                    "board"));
        }
        if (p_.controller->configured() && running.n_sensors > m.board.n_sensors) {
            return refuse(f, AVC_LINK_ERR_RANGE,
                         in_section(range_error("n_sensors", static_cast<float>(running.n_sensors),
                                                static_cast<float>(AVC_MAX_SENSORS),
                                                "at least the configured controller's n_sensors"),
                                    "board"));
        }
    } else {
        // The controller's own settings first, so a bad count or index is named as itself
        // (not as a table that no longer fits); then the tables against them.
        avc_error_t err = make_error(AVC_OK, nullptr);
        const FrequencyRange any{0.0f, 1.0e9f};
        int32_t code = validate_settings(m.controller, any, any, &err);
        if (code != AVC_OK) return refuse(f, AVC_LINK_ERR_CONFIG, core_error(code, err));
        if (m.controller.fs_hz != m.board.fs_hz) {
            return refuse(f, AVC_LINK_ERR_RANGE,
                         in_section(field_error("fs_hz", "must equal board.fs_hz"), "controller"));
        }
        if (m.controller.n_sensors > m.board.n_sensors) {
            return refuse(f, AVC_LINK_ERR_RANGE,
                         in_section(range_error("n_sensors", 1.0f, static_cast<float>(m.board.n_sensors),
                                                "at most board.n_sensors"),
                                    "controller"));
        }
        const bool use_ratio = (m.flags & AVC_SET_CONFIG_USE_TRANSMISSIBILITY) != 0;
        if (tables_.incomplete(AVC_TABLE_SECONDARY) || (use_ratio && tables_.incomplete(AVC_TABLE_TRANSMISSIBILITY))) {
            return refuse(f, AVC_LINK_ERR_STATE,
                         field_error(tables_.incomplete(AVC_TABLE_SECONDARY) ? "secondary_path" : "transmissibility",
                                     "the staged table is incomplete: some of its points never arrived"));
        }
        const PathTable& sec = tables_.secondary();
        if (sec.n_points > 0 && staged_pipelined_ != (m.board.bus_pipeline != 0)) {
            return refuse(f, AVC_LINK_ERR_RANGE,
                         field_error("secondary_path", "staged table measured with the other bus_pipeline "
                                                       "(2 samples of latency)"));
        }
        if (sec.n_points > 0 && (sec.rows != m.controller.n_sensors || sec.cols != m.controller.n_actuators)) {
            return refuse(f, AVC_LINK_ERR_RANGE,
                         field_error("secondary_path", "staged table's rows x cols differ from n_sensors x n_actuators"));
        }
        const avc_table_t path = sec.view();
        const avc_table_t ratio = tables_.transmissibility().view();
        code = validate(m.controller, sec.n_points > 0 ? &path : nullptr,
                        use_ratio && ratio.n_points > 0 ? &ratio : nullptr, &err);
        if (code != AVC_OK) return refuse(f, AVC_LINK_ERR_CONFIG, core_error(code, err));
    }
    if (board_changes) {
        // Restart acquisition at the new rate and map; sample numbering continues.
        p_.board->stop_sampling();
        SampleRecord r;
        while (p_.queue->pop(r)) {
        }
        const avc_board_config_t previous = board_;
        if (!apply_board(m.board, &e)) {
            // The speed source does not start (or the timer failed at a rate it should
            // make): back to the settings that worked.
            DeviceError ignored;
            apply_board(previous, &ignored);
            return refuse(f, AVC_LINK_ERR_RANGE, e);
        }
    }
    if (board_only) {
        ok(f);
        return true;
    }
    pending_ = Pending::kConfigure;
    pending_request_ = LinkServer::id_of(f);
    pending_config_ = m;
    link_.defer(pending_request_);
    // Hold V_DC of the new configuration while it is applied.
    p_.loop->request_hold(idle_code_of(m.controller), idle_code_of(m.controller));
    return true;
}

// New board settings into the sample loop and the speed source (the timer is stopped),
// then the timer restarted.
bool Device::apply_board(const avc_board_config_t& board, DeviceError* e) {
    board_ = board;
    log_.set_board(board_);
    p_.loop->init(sample_loop_config(board_), *p_.adc, *p_.loop->dac_driver(), *p_.controller,
                  *p_.loop->clock_source(), *p_.queue);
    have_tick_ = false;  // sample numbering continues from the next record
    level_alpha_ = 1.0f / (0.1f * board_.fs_hz);
    meter_.init(board_.fs_hz, 0.1f, board_.n_sensors);
    const char* field = nullptr;
    if (!p_.speed->init(board_.speed, board_.gearbox, p_.speed_inputs, &field)) {
        *e = in_section(field_error(field, "this board cannot start that speed source"), "board.speed");
        return false;
    }
    if (gear_ > board_.gearbox.n_gears) gear_ = 0;
    if (!p_.board->start_sampling(board_.fs_hz)) {
        *e = in_section(field_error("fs_hz", "the sample timer did not start at this rate"), "board");
        return false;
    }
    return true;
}

void Device::cmd_table_write(const Frame& f) {
    const avc_frame_header_t& h = f.header;
    if (h.length < sizeof(avc_msg_table_chunk_t)) {
        link_.note_length_error();
        link_.answer(LinkServer::id_of(f), AVC_LINK_ERR_LENGTH, nullptr, 0);
        return;
    }
    avc_msg_table_chunk_t c;
    memcpy(&c, f.payload, sizeof(c));
    if (p_.identifier->state() == AVC_IDENT_RUNNING) {
        return error(f, AVC_LINK_ERR_STATE, field_error("table", "an identification is writing the staged table"));
    }
    const uint32_t cells = static_cast<uint32_t>(c.rows) * c.cols;
    if (c.count <= AVC_TABLE_CHUNK_POINTS && h.length != sizeof(c) + c.count * (1u + 2u * cells) * 4u) {
        link_.note_length_error();
        link_.answer(LinkServer::id_of(f), AVC_LINK_ERR_LENGTH, nullptr, 0);
        return;
    }
    DeviceError e;
    if (!tables_.write(c, f.payload + sizeof(c), &e)) return error(f, AVC_LINK_ERR_RANGE, in_section(e, "table"));
    if (c.table == AVC_TABLE_SECONDARY) staged_pipelined_ = c.pipelined != 0;
    table_sent_since_applied_[c.table] = true;
    ok(f);
}

void Device::cmd_table_read(const Frame& f) {
    if (!expect(f, sizeof(avc_msg_table_read_t))) return;
    avc_msg_table_read_t r;
    memcpy(&r, f.payload, sizeof(r));
    if (r.table == AVC_TABLE_SECONDARY && p_.identifier->state() == AVC_IDENT_RUNNING) {
        return error(f, AVC_LINK_ERR_STATE, field_error("table", "an identification is writing it"));
    }
    uint8_t out[AVC_LINK_MAX_PAYLOAD];
    avc_msg_table_chunk_t head{};
    DeviceError e;
    const uint32_t n = tables_.read(r.table, r.first_point, r.count, out + sizeof(head), &head, &e);
    // Out of range, or nothing to read (empty or incomplete).
    if (n == 0) return error(f, e.has_range ? AVC_LINK_ERR_RANGE : AVC_LINK_ERR_NOT_FOUND, in_section(e, "table"));
    memcpy(out, &head, sizeof(head));
    ok(f, out, static_cast<uint32_t>(sizeof(head)) + n);
}

void Device::cmd_set_rpm(const Frame& f) {
    if (!expect(f, sizeof(avc_msg_rpm_t))) return;
    avc_msg_rpm_t m;
    memcpy(&m, f.payload, sizeof(m));
    const bool gear_only = (m.flags & AVC_RPM_GEAR_ONLY) != 0;
    const bool keep_gear = (m.flags & AVC_RPM_KEEP_GEAR) != 0;
    if ((m.flags & ~(AVC_RPM_GEAR_ONLY | AVC_RPM_KEEP_GEAR)) != 0 || (gear_only && keep_gear)) {
        return error(f, AVC_LINK_ERR_RANGE, field_error("flags", "AVC_RPM_GEAR_ONLY or AVC_RPM_KEEP_GEAR, not both"));
    }
    const avc_speed_config_t& sp = board_.speed;
    if (!gear_only) {
        if (sp.source != AVC_SPEED_HOST) {
            return error(f, AVC_LINK_ERR_STATE,
                         in_section(field_error("source", sp.source == AVC_SPEED_TACH
                                                              ? "the speed comes from the tachometer: send the gear only"
                                                              : "the speed comes from CAN: send the gear only"),
                                    "board.speed"));
        }
        if (!(m.rpm >= 0.0f && m.rpm <= kMaxRpm)) {
            return error(f, AVC_LINK_ERR_RANGE, range_error("rpm", 0.0f, kMaxRpm, "1/min"));
        }
    }
    if (!keep_gear) {
        if (sp.source == AVC_SPEED_CAN && sp.can_gear.enabled) {
            return error(f, AVC_LINK_ERR_STATE,
                         in_section(field_error("can_gear", "the gear comes from CAN"), "board.speed"));
        }
        if (m.gear > board_.gearbox.n_gears) {
            return error(f, AVC_LINK_ERR_RANGE,
                         range_error("gear", 0.0f, static_cast<float>(board_.gearbox.n_gears),
                                     board_.gearbox.n_gears > 0 ? "a gear of board.gearbox, 0 for not known"
                                                                : "0: board.gearbox describes no gears"));
        }
        gear_ = m.gear;
    }
    if (!gear_only) rpm_ = m.rpm;
    p_.loop->post_operating_point(m.rpm, m.gear, m.flags);
    ok(f);
}

void Device::cmd_control(const Frame& f) {
    if (!expect(f, sizeof(avc_msg_control_t))) return;
    avc_msg_control_t m;
    memcpy(&m, f.payload, sizeof(m));
    if (m.action > AVC_CONTROL_CLEAR_FAULTS) {
        return error(f, AVC_LINK_ERR_RANGE, range_error("action", 0.0f, 2.0f, "0 stop, 1 start, 2 clear faults"));
    }
    if (m.action == AVC_CONTROL_START) {
        if (!p_.controller->configured()) {
            return error(f, AVC_LINK_ERR_STATE, field_error("controller", "not configured: set a configuration first"));
        }
        if (p_.identifier->state() == AVC_IDENT_RUNNING) {
            return error(f, AVC_LINK_ERR_STATE, field_error("controller", "an identification is running"));
        }
        // Started on a lost source the harmonics would sit on stale frequencies.
        if (board_.speed.source != AVC_SPEED_HOST && !p_.speed->valid()) {
            return error(f, AVC_LINK_ERR_STATE,
                         field_error("speed", "the speed source is lost: start once avc monitor shows it valid"));
        }
    }
    // The interrupt takes one action per sample: a second one in the same pass would
    // overwrite the first after both were acknowledged.
    const SampleLoop::Action action = m.action == AVC_CONTROL_START  ? SampleLoop::kEnable
                                      : m.action == AVC_CONTROL_STOP ? SampleLoop::kDisable
                                                                     : SampleLoop::kClearFaults;
    if (!p_.loop->post_action(action)) {
        return link_.answer_error(LinkServer::id_of(f), AVC_LINK_ERR_BUSY,
                                  field_error("action", "the previous control action is still being applied; retry"));
    }
    if (m.action == AVC_CONTROL_START) {
        log_.event(AVC_EVENT_START, 0, nullptr, 0, next_sample_);
    } else if (m.action == AVC_CONTROL_STOP) {
        p_.identifier->abort();
        log_.event(AVC_EVENT_STOP, 0, nullptr, 0, next_sample_);
    } else {
        last_faults_ = 0;
    }
    ok(f);
}

void Device::cmd_stream(const Frame& f) {
    if (!expect(f, sizeof(avc_msg_stream_t))) return;
    avc_msg_stream_t m;
    memcpy(&m, f.payload, sizeof(m));
    DeviceError e;
    if (!stream_.configure(m, &e)) return error(f, AVC_LINK_ERR_RANGE, in_section(e, "stream"));
    ok(f);
}

void Device::cmd_ident_start(const Frame& f) {
    if (!expect(f, sizeof(avc_msg_ident_t))) return;
    avc_msg_ident_t m;
    memcpy(&m, f.payload, sizeof(m));
    if (p_.controller->configured() && p_.controller->state() != AVC_STATE_IDLE &&
        p_.controller->state() != AVC_STATE_FAULTED) {
        return error(f, AVC_LINK_ERR_STATE, field_error("controller", "running: stop control before identifying"));
    }
    DeviceError e;
    const uint8_t code = p_.identifier->start(m, board_.n_sensors, board_.fs_hz, tables_.secondary(), &e);
    if (code != AVC_LINK_OK) return error(f, code, e);
    tables_.mark_secondary_complete();
    staged_pipelined_ = board_.bus_pipeline != 0;  // measured through the buses as they run now
    table_sent_since_applied_[AVC_TABLE_SECONDARY] = false;  // the board's own measurement now
    ident_apply_ = m.apply != 0;
    ident_apply_result_ = 0;
    last_ident_state_ = AVC_IDENT_RUNNING;
    log_.event(AVC_EVENT_IDENT_START, m.actuator, &m, sizeof(m), next_sample_);
    ok(f);
}

void Device::cmd_log_start(const Frame& f) {
    if (!expect(f, sizeof(avc_msg_log_start_t))) return;
    avc_msg_log_start_t m;
    memcpy(&m, f.payload, sizeof(m));
    if (!valid_name(m.name)) return error(f, AVC_LINK_ERR_RANGE, name_error());
    if (m.flags & ~AVC_LOG_START_OVERWRITE) {
        return error(f, AVC_LINK_ERR_RANGE, in_section(field_error("flags", "only AVC_LOG_START_OVERWRITE"), "log"));
    }
    if (log_.is_open()) return error(f, AVC_LINK_ERR_STATE, field_error("log", "a log is already recording"));
    if (read_handle_ >= 0 && strcmp(read_name_, m.name) == 0) {
        p_.store->close(read_handle_);
        read_handle_ = -1;
    }
    // Unique per file: the board's changing bits, the host's, and the count of logs.
    const uint32_t nonce = mix32(p_.board->random32() ^ mix32(m.nonce) ^ mix32(++logs_opened_ * 0x9E3779B9u));
    const uint32_t preallocate = m.preallocate_bytes > 0 ? m.preallocate_bytes : kLogPreallocateDefault;
    switch (log_.open(m.name, preallocate, nonce, (m.flags & AVC_LOG_START_OVERWRITE) != 0, next_sample_)) {
        case LogSession::OpenResult::kOk: return ok(f);
        case LogSession::OpenResult::kExists:
            return error(f, AVC_LINK_ERR_STATE,
                         in_section(field_error("name", "a file of this name exists: choose another or overwrite"),
                                    "log"));
        default: return error(f, AVC_LINK_ERR_FILE, in_section(field_error("name", "cannot create the file"), "log"));
    }
}

void Device::cmd_log_stop(const Frame& f) {
    if (!expect(f, 0)) return;
    if (!log_.is_open()) return error(f, AVC_LINK_ERR_STATE, field_error("log", "no log is recording"));
    log_.close();
    if (log_.state() == AVC_LOG_FAILED) {
        return error(f, AVC_LINK_ERR_FILE, field_error("log", "the card reported write errors; the file may be short"));
    }
    ok(f);
}

void Device::cmd_log_list(const Frame& f) {
    if (!expect(f, sizeof(avc_msg_log_list_t))) return;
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
    if (m.index >= total) {
        DeviceError err = range_error("index", 0.0f, static_cast<float>(total), "no such entry");
        err.section = "log";
        err.index = m.index;
        return error(f, AVC_LINK_ERR_NOT_FOUND, err);
    }
    e.index = m.index;
    e.total = static_cast<uint16_t>(total);
    ok(f, &e, sizeof(e));
}

void Device::cmd_log_read(const Frame& f) {
    if (!expect(f, sizeof(avc_msg_log_read_t))) return;
    avc_msg_log_read_t m;
    memcpy(&m, f.payload, sizeof(m));
    if (!valid_name(m.name)) return error(f, AVC_LINK_ERR_RANGE, name_error());
    if (log_.is_open() && strcmp(m.name, log_.name()) == 0) {
        return error(f, AVC_LINK_ERR_STATE, in_section(field_error("name", "the log is still recording"), "log"));
    }
    if (read_handle_ < 0 || strcmp(read_name_, m.name) != 0) {
        if (read_handle_ >= 0) p_.store->close(read_handle_);
        read_handle_ = p_.store->open(m.name, false);
        read_offset_ = 0;
        if (read_handle_ < 0) return error(f, AVC_LINK_ERR_NOT_FOUND, in_section(field_error("name", "no such file"), "log"));
        copy_name(read_name_, m.name, sizeof(read_name_));
    }
    if (m.offset != read_offset_ && !p_.store->seek(read_handle_, m.offset)) {
        return error(f, AVC_LINK_ERR_FILE, in_section(field_error("offset", "cannot seek there"), "log"));
    }
    uint8_t out[AVC_LINK_MAX_PAYLOAD];
    const uint32_t room = AVC_LINK_MAX_PAYLOAD - sizeof(m);
    const uint32_t want = m.count < room ? m.count : room;
    const int32_t n = p_.store->read(read_handle_, out + sizeof(m), want);
    if (n < 0) return error(f, AVC_LINK_ERR_FILE, in_section(field_error("name", "read failed"), "log"));
    read_offset_ = m.offset + static_cast<uint32_t>(n);
    m.count = static_cast<uint16_t>(n);
    memcpy(out, &m, sizeof(m));
    ok(f, out, sizeof(m) + static_cast<uint32_t>(n));
}

void Device::cmd_log_delete(const Frame& f) {
    if (!expect(f, sizeof(avc_msg_log_name_t))) return;
    avc_msg_log_name_t m;
    memcpy(&m, f.payload, sizeof(m));
    if (!valid_name(m.name)) return error(f, AVC_LINK_ERR_RANGE, name_error());
    if (log_.is_open() && strcmp(m.name, log_.name()) == 0) {
        return error(f, AVC_LINK_ERR_STATE, in_section(field_error("name", "the log is still recording"), "log"));
    }
    if (read_handle_ >= 0 && strcmp(read_name_, m.name) == 0) {
        p_.store->close(read_handle_);
        read_handle_ = -1;
    }
    if (!p_.store->remove(m.name)) return error(f, AVC_LINK_ERR_NOT_FOUND, in_section(field_error("name", "no such file"), "log"));
    ok(f);
}

// ---------------------------------------------------------------- pending changes

uint16_t Device::idle_code() const { return idle_code_of(p_.controller->config()); }

uint16_t Device::idle_code_of(const avc_config_t& c) {
    // The configuration was validated: amp_gain and dac_vref are inside their ranges.
    float code = c.v_dc / c.amp_gain / c.dac_vref * 4096.0f + 0.5f;
    if (!(code >= 0.0f)) code = 0.0f;
    if (code > 4095.0f) code = 4095.0f;
    return static_cast<uint16_t>(code);
}

void Device::apply_pending() {
    if (pending_ == Pending::kNone || !p_.loop->held()) return;
    if (pending_ == Pending::kConfigure) {
        const avc_table_t path = tables_.secondary().view();
        const avc_table_t ratio = tables_.transmissibility().view();
        const bool use_ratio = (pending_config_.flags & AVC_SET_CONFIG_USE_TRANSMISSIBILITY) != 0;
        avc_error_t err = make_error(AVC_OK, nullptr);
        const int32_t code = p_.controller->configure(pending_config_.controller, path.n_points > 0 ? &path : nullptr,
                                                      use_ratio && ratio.n_points > 0 ? &ratio : nullptr, &err);
        p_.loop->release_hold();
        pending_ = Pending::kNone;
        last_faults_ = 0;
        if (code != AVC_OK) {
            link_.answer_error(pending_request_, AVC_LINK_ERR_CONFIG, core_error(code, err));
            discard_new_tables();
            return;
        }
        // The staged tables the controller took are its own now.
        table_sent_since_applied_[AVC_TABLE_SECONDARY] = false;
        if (use_ratio) table_sent_since_applied_[AVC_TABLE_TRANSMISSIBILITY] = false;
        avc_msg_config_t applied = pending_config_;
        applied.board = board_;
        log_.event(AVC_EVENT_CONFIG, 0, &applied, sizeof(applied), next_sample_);
        link_.answer(pending_request_, AVC_LINK_OK, nullptr, 0);
    } else if (pending_ == Pending::kSetPath) {
        const avc_table_t path = tables_.secondary().view();
        avc_error_t err = make_error(AVC_OK, nullptr);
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
            log_.lost(next_sample_, gap);
            stream_.on_lost(gap);
            meter_.skip(gap);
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
    float error_v[AVC_MAX_SENSORS];
    for (int s = 0; s < board_.n_sensors; ++s) {
        const float v = (static_cast<float>(r.adc[board_.sensor_channel[s]]) + 0.5f) * volts_per_code - p_.loop->bias_v(s);
        level_v2_[s] += level_alpha_ * (v * v - level_v2_[s]);
        error_v[s] = v;
    }
    meter_.add(error_v);
    if (!have_gear_ || r.gear != record_gear_) {
        // A gear change sits between the blocks taken before and after it.
        if (have_gear_) {
            const avc_msg_rpm_t op{r.rpm, r.gear, 0, {0, 0}};
            uint32_t bits;
            memcpy(&bits, &r.rpm, sizeof(bits));
            log_.event(AVC_EVENT_RPM, bits, &op, sizeof(op), sample);
        }
        have_gear_ = true;
        record_gear_ = r.gear;
    }
    log_.on_record(r, sample);
    stream_.on_record(r, sample);
}

// ---------------------------------------------------------------- main loop

void Device::watch_events() {
    avc_status_t cs{};
    p_.loop->read_consistent([&] { p_.controller->status(&cs); });
    const uint32_t fresh = cs.faults & ~last_faults_;
    if (fresh != 0) {
        const avc_msg_fault_event_t ev{next_sample_, cs.faults, cs.state};
        link_.event(AVC_CMD_EVENT_FAULT, 0, &ev, sizeof(ev));
        log_.event(AVC_EVENT_FAULT, cs.faults, nullptr, 0, next_sample_);
    }
    last_faults_ = cs.faults;
    // The meter follows the controller's harmonics; their levels as control starts are kept.
    float frequencies[AVC_MAX_HARMONICS] = {};
    const int32_t n = p_.controller->configured() ? cs.n_harmonics : 0;
    for (int32_t k = 0; k < n && k < AVC_MAX_HARMONICS; ++k) frequencies[k] = cs.frequencies_hz[k];
    meter_.set_frequencies(frequencies, n);
    if (cs.state == AVC_STATE_ARMING && last_state_ != AVC_STATE_ARMING) meter_.capture_before();
    last_state_ = cs.state;
    const uint8_t ident = p_.identifier->state();
    if (ident != last_ident_state_) {
        last_ident_state_ = ident;
        if (ident == AVC_IDENT_DONE || ident == AVC_IDENT_ABORTED) {
            const PathTable& sec = tables_.secondary();
            const bool fits = p_.controller->configured() && sec.rows == p_.controller->config().n_sensors &&
                              sec.cols == p_.controller->config().n_actuators;
            if (ident == AVC_IDENT_DONE && ident_apply_) {
                if (fits && pending_ == Pending::kNone) {
                    pending_ = Pending::kSetPath;
                    p_.loop->request_hold(idle_code(), idle_code());
                } else {
                    ident_apply_result_ = AVC_IDENT_APPLY_NO_CONTROLLER;
                }
            }
            const avc_msg_ident_status_t st = ident_status();
            link_.event(AVC_CMD_EVENT_IDENT_DONE, 0, &st, sizeof(st));
            log_.event(AVC_EVENT_IDENT_DONE, ident, &st, sizeof(st), next_sample_);
        }
    }
}

void Device::poll() {
    link_.receive(*this);
    apply_pending();
    drain_ring();
    watch_events();
    log_.service(kSectorsPerPoll, p_.board->uptime_ms());
    link_.flush();
}

void Device::shutdown() {
    drain_ring();
    log_.close();
    stream_.flush();
    link_.flush();
}

void Device::status(avc_msg_status_t* out) const {
    avc_msg_status_t& st = *out;
    st = avc_msg_status_t{};
    SampleLoopStatus ls{};
    // One sample's view of everything the interrupt updates.
    float coefficients[AVC_MAX_ACTUATORS * AVC_MAX_HARMONICS * 2] = {};
    p_.loop->read_consistent([&] {
        p_.controller->status(&st.controller);
        if (p_.controller->configured()) p_.controller->coefficients(coefficients);
        ls = p_.loop->status();
        p_.speed->status(&st.speed);
        for (int s = 0; s < AVC_MAX_SENSORS; ++s) st.bias_v[s] = p_.loop->bias_v(s);
    });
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
    st.bus_timeouts = ls.bus_timeouts;
    st.ring_dropped = p_.queue->dropped();
    st.stream_dropped = stream_.dropped();
    st.link = link_.counters();
    st.log_state = log_.state();
    st.log_records = log_.records();
    st.log_bytes = log_.bytes_written();
    st.log_dropouts = log_.dropped();
    st.log_write_errors = log_.errors();
    st.log_syncs = log_.syncs();
    // The source's view now (the controller's status has the operating point it follows).
    st.rpm = st.speed.rpm;
    st.gear = st.speed.gear;
    st.configured = p_.controller->configured() ? 1u : 0u;
    st.ident = ident_status();
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) st.level_v2[s] = s < board_.n_sensors ? level_v2_[s] : 0.0f;
    for (int n = 0; n < AVC_MAX_HARMONICS; ++n) {
        for (int s = 0; s < AVC_MAX_SENSORS; ++s) {
            st.harmonic_level_v[n][s] = meter_.level_v(n, s);
            st.harmonic_level_before_v[n][s] = meter_.level_before_v(n, s);
        }
    }
    if (p_.controller->configured()) {
        const avc_config_t& c = p_.controller->config();
        // Coefficients are [actuator][harmonic][Uc, Us]: each harmonic adds |U| to the peak.
        for (int a = 0; a < c.n_actuators; ++a) {
            float peak = 0.0f;
            for (int k = 0; k < c.n_harmonics; ++k) {
                const float uc = coefficients[(a * c.n_harmonics + k) * 2];
                const float us = coefficients[(a * c.n_harmonics + k) * 2 + 1];
                peak += sqrtf(uc * uc + us * us);
            }
            st.drive_amplitude_v[a] = peak * st.controller.output_gain;
        }
        const float up = c.v_max - c.v_dc;
        const float down = c.v_dc - c.v_min;
        st.drive_limit_v = up < down ? up : down;
    }
}

}  // namespace avc
