#include "avc/app/log_session.hpp"

#include <string.h>

#include "avc/app/names.hpp"

namespace avc {

static_assert(sizeof(avc_log_file_header_t) + 16 <= AVC_LOG_MAX_RECORD, "file header fits a record");
static_assert(sizeof(avc_msg_config_t) + sizeof(avc_log_event_t) <= AVC_LOG_MAX_RECORD, "config event fits");

void LogSession::init(hal::FileStore& store, uint8_t* buffer, uint32_t capacity, const LogIdentity& identity,
                      const SampleLoop& loop, const Controller& controller) {
    store_ = &store;
    loop_ = &loop;
    controller_ = &controller;
    identity_ = identity;
    writer_.init(store, buffer, capacity);
    state_ = AVC_LOG_IDLE;
}

LogSession::OpenResult LogSession::open(const char* name, uint32_t preallocate, uint32_t nonce, bool overwrite,
                                        uint64_t next_sample) {
    if (writer_.is_open()) return OpenResult::kFailed;
    // Asked of the file system, not by opening: with every handle in use an open fails
    // even for an existing file, which must still never be overwritten unasked.
    if (!overwrite && store_->exists(name)) return OpenResult::kExists;
    if (!writer_.open(name, preallocate, nonce)) {
        state_ = AVC_LOG_FAILED;
        return OpenResult::kFailed;
    }
    copy_name(name_, name, sizeof(name_));
    fill_ = 0;
    blocks_ = 0;
    samples_ = 0;
    dropped_ = 0;
    dropout_count_ = 0;
    failures_ = 0;
    avc_log_file_header_t h{};
    h.format_major = AVC_LOG_FORMAT_MAJOR;
    h.format_minor = AVC_LOG_FORMAT_MINOR;
    h.firmware_version = identity_.firmware_version;
    copy_name(h.firmware, identity_.firmware, sizeof(h.firmware));
    copy_name(h.build, identity_.build, sizeof(h.build));
    copy_name(h.board_name, identity_.board, sizeof(h.board_name));
    h.start_sample = next_sample;
    h.adc_volts_per_code = board_.adc_vref_v / 4096.0f;
    const bool configured = controller_->configured();
    const avc_config_t cc = configured ? controller_->config() : default_config();
    h.dac_volts_per_code = cc.dac_vref / 4096.0f;
    h.config_size = sizeof(avc_config_t);
    h.controller_configured = configured ? 1u : 0u;
    copy_name(h.units, "adc,dac: codes (x volts_per_code = V); rpm: 1/min; coef: amp V", sizeof(h.units));
    h.board = board_;
    h.controller = cc;
    const LogPart part{&h, sizeof(h)};
    writer_.append(AVC_LOG_FILE_HEADER, &part, 1);
    event(AVC_EVENT_LOG_START, 0, nullptr, 0, next_sample);
    return OpenResult::kOk;
}

void LogSession::close() {
    if (!writer_.is_open()) return;
    flush_block();
    flush_dropout();
    const avc_log_end_t e{samples_, blocks_, dropped_};
    const LogPart part{&e, sizeof(e)};
    writer_.append(AVC_LOG_END, &part, 1);
    if (!writer_.close()) ++failures_;
    state_ = failures_ == 0 && writer_.write_errors() == 0 ? AVC_LOG_IDLE : AVC_LOG_FAILED;
}

void LogSession::on_record(const SampleRecord& r, uint64_t sample) {
    if (!writer_.is_open()) return;
    if (fill_ == 0) first_ = sample;
    const uint32_t n_adc = board_.adc_channels;
    for (uint32_t c = 0; c < n_adc; ++c) adc_[fill_ * n_adc + c] = r.adc[c];
    dac_[fill_ * 2] = r.dac[0];
    dac_[fill_ * 2 + 1] = r.dac[1];
    bad_[fill_] = r.bad_channels;
    last_state_ = r.controller_state;
    rpm_ = r.rpm;
    gear_ = r.gear;
    if (++fill_ >= board_.log_block_samples) flush_block();
}

void LogSession::lost(uint64_t first, uint32_t count) {
    if (!writer_.is_open()) return;
    flush_block();
    note_dropout(first, count, 1);
    flush_dropout();
}

// A dropout not yet in the file: write it now if the buffer has room.
bool LogSession::flush_dropout() {
    if (dropout_count_ == 0) return true;
    const avc_log_dropout_t d{dropout_first_, dropout_count_, dropout_reason_};
    const LogPart part{&d, sizeof(d)};
    if (!writer_.append(AVC_LOG_DROPOUT, &part, 1)) return false;
    dropout_count_ = 0;
    return true;
}

// Samples [first, first + count) will not be in the file. Consecutive losses merge into
// one record; a loss always follows the samples before it, so the range stays exact.
void LogSession::note_dropout(uint64_t first, uint32_t count, uint32_t reason) {
    dropped_ += count;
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

void LogSession::flush_block() {
    if (fill_ == 0 || !writer_.is_open()) return;
    const uint32_t n = fill_;
    fill_ = 0;
    // A dropout still waiting for room goes first, so records stay in sample order.
    if (!flush_dropout()) {
        note_dropout(first_, n, 2);
        return;
    }
    avc_log_data_t h{};
    h.first_sample = first_;
    h.block = blocks_;
    h.n_samples = static_cast<uint16_t>(n);
    h.n_adc = board_.adc_channels;
    h.n_dac = AVC_MAX_ACTUATORS;
    h.rpm = rpm_;
    h.state = last_state_;
    h.gear = gear_;
    float coefficients[AVC_MAX_ACTUATORS * AVC_MAX_HARMONICS * 2];
    float frequencies[AVC_MAX_HARMONICS] = {};
    uint32_t faults = 0;
    uint8_t na = 0;
    uint8_t nh = 0;
    // One consistent copy of what the interrupt updates (the set of one sample).
    loop_->read_consistent([&] {
        faults = controller_->faults();
        if (controller_->configured()) {
            na = static_cast<uint8_t>(controller_->config().n_actuators);
            nh = static_cast<uint8_t>(controller_->config().n_harmonics);
            controller_->coefficients(coefficients);
        } else {
            na = nh = 0;
        }
    });
    h.faults = faults;
    h.n_actuators = na;
    h.n_harmonics = nh;
    // The frequencies of the block's own operating point, as the stream's.
    for (uint8_t k = 0; k < nh; ++k) frequencies[k] = harmonic_frequency_hz(controller_->config(), k, rpm_, gear_);
    const uint32_t bad_bytes = (n + 3u) & ~3u;
    for (uint32_t i = n; i < bad_bytes; ++i) bad_[i] = 0;
    // Format 2.1 appends the tracked frequencies; a 2.0 reader stops after the coefficients.
    const LogPart parts[6] = {
        {&h, sizeof(h)},
        {adc_, n * h.n_adc * 2u},
        {dac_, n * h.n_dac * 2u},
        {bad_, bad_bytes},
        {coefficients, static_cast<uint32_t>(na) * nh * 8u},
        {frequencies, static_cast<uint32_t>(nh) * 4u},
    };
    if (!writer_.append(AVC_LOG_DATA, parts, 6)) {
        note_dropout(first_, n, 2);  // buffer full: the card is behind
        return;
    }
    samples_ += n;
    ++blocks_;
    if (blocks_ % board_.log_sync_blocks == 0) {
        // The marker goes into the file, and what precedes it onto the card.
        const avc_log_sync_t sync{first_ + n, blocks_, uptime_ms_};
        const LogPart part{&sync, sizeof(sync)};
        if (writer_.append(AVC_LOG_SYNC, &part, 1)) writer_.request_sync();
    }
}

void LogSession::event(uint16_t code, uint32_t value, const void* data, uint32_t size, uint64_t sample) {
    if (!writer_.is_open()) return;
    flush_block();  // events sit between the blocks they separate
    const avc_log_event_t e{sample, code, 0, value};
    const LogPart parts[2] = {{&e, sizeof(e)}, {data, size}};
    if (!writer_.append(AVC_LOG_EVENT, parts, size > 0 ? 2 : 1)) ++failures_;
}

void LogSession::service(uint32_t max_sectors, uint32_t uptime_ms) {
    uptime_ms_ = uptime_ms;
    if (writer_.is_open()) writer_.service(max_sectors);
}

}  // namespace avc
