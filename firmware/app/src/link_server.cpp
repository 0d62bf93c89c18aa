#include "avc/app/link_server.hpp"

#include <string.h>

namespace avc {

bool LinkServer::init(hal::ByteLink& link, uint8_t* tx_buffer, uint32_t tx_capacity) {
    link_ = &link;
    tx_ = tx_buffer;
    const bool fits = tx_buffer != nullptr && (tx_capacity & (tx_capacity - 1u)) == 0 &&
                      tx_capacity >= kReserve + AVC_LINK_MAX_ENCODED;
    capacity_ = fits ? tx_capacity : 0;  // 0: queue_bytes never finds room
    head_ = tail_ = 0;
    decoder_.reset();
    for (Answer& a : answers_) a.state = Slot::kEmpty;
    return fits;
}

void LinkServer::reset_counters() {
    counters_ = avc_link_counters_t{};
    bad_frames_ = 0;
}

LinkServer::Answer* LinkServer::find(uint16_t seq, uint32_t crc) {
    for (Answer& a : answers_) {
        if (a.state != Slot::kEmpty && a.seq == seq && a.crc == crc) return &a;
    }
    return nullptr;
}

// A slot for a new request: an empty one, else the oldest that is neither in hand nor
// deferred nor still waiting to be sent.
LinkServer::Answer* LinkServer::claim(uint16_t seq, uint32_t crc) {
    Answer* slot = nullptr;
    for (Answer& a : answers_) {
        if (a.state == Slot::kEmpty) {
            slot = &a;
            break;
        }
    }
    for (int k = 0; slot == nullptr && k < kAnswers; ++k) {
        Answer& a = answers_[(next_victim_ + static_cast<uint32_t>(k)) % kAnswers];
        if (a.state == Slot::kAnswered && !a.unsent) slot = &a;
    }
    if (slot == nullptr) return nullptr;
    next_victim_ = static_cast<uint32_t>(slot - answers_ + 1) % kAnswers;
    slot->state = Slot::kInHand;
    slot->unsent = false;
    slot->seq = seq;
    slot->crc = crc;
    slot->size = 0;
    return slot;
}

void LinkServer::receive(RequestHandler& handler) {
    uint8_t bytes[256];
    uint32_t total = 0;
    while (total < kMaxRxPerPoll) {
        const uint32_t n = link_->read(bytes, sizeof(bytes));
        if (n == 0) break;
        total += n;
        for (uint32_t i = 0; i < n; ++i) {
            const FrameResult r = decoder_.push(bytes[i]);
            if (r == FrameResult::kError) {
                switch (decoder_.error()) {
                    case AVC_LINK_ERR_CRC: ++counters_.rx_crc_errors; break;
                    case AVC_LINK_ERR_VERSION: ++counters_.rx_version_errors; break;
                    case AVC_LINK_ERR_LENGTH: ++counters_.rx_length_errors; break;
                    default: ++counters_.rx_cobs_errors; break;
                }
                avc_msg_frame_error_t ev{++bad_frames_, decoder_.error(), {0, 0, 0}};
                event(AVC_CMD_EVENT_FRAME_ERROR, decoder_.error(), &ev, sizeof(ev));
                continue;
            }
            if (r != FrameResult::kFrame) continue;
            const Frame& f = decoder_.frame();
            const avc_frame_header_t& h = f.header;
            if (h.kind != AVC_KIND_REQUEST) {
                ++counters_.rx_unknown_commands;
                uint8_t encoded[AVC_LINK_MAX_ENCODED];
                uint32_t size = 0;
                if (!send(AVC_KIND_RESPONSE, h.command, AVC_LINK_ERR_KIND, h.seq, nullptr, 0, 0, encoded, &size)) {
                    ++counters_.tx_dropped_frames;
                }
                continue;
            }
            ++counters_.rx_frames;
            if (Answer* cached = find(h.seq, f.crc)) {
                // A retransmission: the same bytes again, never the action again. In hand or
                // deferred: the answer is on its way.
                ++counters_.rx_retransmissions;
                if (cached->state == Slot::kAnswered && !cached->unsent &&
                    !queue_bytes(cached->bytes, cached->size, 0)) {
                    cached->unsent = true;
                    ++counters_.tx_deferred_answers;
                }
                continue;
            }
            if (rx_seen_ && h.seq != static_cast<uint16_t>(rx_last_seq_ + 1u)) {
                // A small jump is lost requests; a large one is a new host session.
                const uint16_t gap = static_cast<uint16_t>(h.seq - rx_last_seq_ - 1u);
                if (gap < 1024u) counters_.rx_seq_gaps += gap;
            }
            rx_seen_ = true;
            rx_last_seq_ = h.seq;
            if (claim(h.seq, f.crc) == nullptr) {
                // Every slot holds an answer still to be sent or a deferred request: the host
                // has more requests in flight than the board keeps answers for.
                uint8_t encoded[AVC_LINK_MAX_ENCODED];
                uint32_t size = 0;
                if (!send(AVC_KIND_RESPONSE, h.command, AVC_LINK_ERR_BUSY, h.seq, nullptr, 0, 0, encoded, &size)) {
                    ++counters_.tx_dropped_frames;
                }
                continue;
            }
            handler.on_request(f);
        }
    }
}

bool LinkServer::queue_bytes(const uint8_t* data, uint32_t n, uint32_t reserve) {
    const uint32_t free_bytes = capacity_ - (head_ - tail_);
    if (n == 0 || n + reserve > free_bytes) return false;
    const uint32_t at = head_ & (capacity_ - 1u);
    const uint32_t first = n < capacity_ - at ? n : capacity_ - at;  // up to the ring's end
    memcpy(tx_ + at, data, first);
    memcpy(tx_, data + first, n - first);
    head_ += n;
    ++counters_.tx_frames;
    return true;
}

bool LinkServer::send(uint8_t kind, uint8_t command, uint8_t status, uint16_t ack, const void* payload, uint32_t size,
                      uint32_t reserve, uint8_t* encoded, uint32_t* encoded_size) {
    avc_frame_header_t h{AVC_PROTOCOL_VERSION, kind, tx_seq_, ack, command, status, 0};
    const uint32_t n = static_cast<uint32_t>(encode_frame(h, static_cast<const uint8_t*>(payload), size, encoded));
    *encoded_size = n;
    ++tx_seq_;  // numbered even when it waits or is dropped: the host sees the gap
    return queue_bytes(encoded, n, reserve);
}

void LinkServer::answer(const RequestId& request, uint8_t status, const void* payload, uint32_t size) {
    Answer* slot = find(request.seq, request.crc);
    uint8_t scratch[AVC_LINK_MAX_ENCODED];
    uint8_t* encoded = slot != nullptr ? slot->bytes : scratch;
    uint32_t n = 0;
    const bool queued = send(AVC_KIND_RESPONSE, request.command, status, request.seq, payload, size, 0, encoded, &n);
    if (slot == nullptr) return;  // not a request of this session any more: sent if it fit
    slot->state = Slot::kAnswered;
    slot->size = n;
    slot->unsent = !queued;
    if (!queued) ++counters_.tx_deferred_answers;
}

void LinkServer::answer_error(const RequestId& request, uint8_t status, const DeviceError& e) {
    avc_msg_config_error_t m;
    pack_error(e, &m);
    answer(request, status, &m, sizeof(m));
}

void LinkServer::defer(const RequestId& request) {
    if (Answer* slot = find(request.seq, request.crc)) slot->state = Slot::kDeferred;
}

bool LinkServer::event(uint8_t command, uint8_t status, const void* payload, uint32_t size) {
    uint8_t encoded[AVC_LINK_MAX_ENCODED];
    uint32_t n = 0;
    if (send(AVC_KIND_EVENT, command, status, 0, payload, size, kReserve, encoded, &n)) return true;
    ++counters_.tx_dropped_frames;
    return false;
}

bool LinkServer::stream(const void* payload, uint32_t size) {
    uint8_t encoded[AVC_LINK_MAX_ENCODED];
    uint32_t n = 0;
    if (send(AVC_KIND_STREAM, AVC_CMD_STREAM_DATA, 0, 0, payload, size, kReserve, encoded, &n)) return true;
    ++counters_.tx_dropped_frames;
    return false;
}

void LinkServer::send_waiting_answers() {
    for (Answer& a : answers_) {
        if (a.state == Slot::kAnswered && a.unsent && queue_bytes(a.bytes, a.size, 0)) a.unsent = false;
    }
}

void LinkServer::flush() {
    send_waiting_answers();
    while (head_ != tail_) {
        const uint32_t at = tail_ & (capacity_ - 1u);
        uint32_t n = head_ - tail_;
        if (n > capacity_ - at) n = capacity_ - at;
        const uint32_t w = link_->write(tx_ + at, n);
        tail_ += w;
        counters_.tx_bytes += w;
        if (w < n) break;  // the host is not taking more now; try next pass
    }
    send_waiting_answers();
}

}  // namespace avc
