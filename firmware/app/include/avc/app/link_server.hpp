// The board's side of the link (shared/avc/protocol.h): frames in, requests to the
// handler, answers, events and stream frames out through a transmit ring.
//
// Every request is answered exactly once. Answers are kept, by the request's sequence
// number and CRC, for the last kAnswers requests: a retransmission (the host lost the
// answer) gets the same bytes again and is never run twice, even when other requests
// came in between. Answers always get room: stream and event frames leave kReserve bytes
// free and are dropped (counted) when short; an answer that still does not fit waits in
// its cache slot and goes out before anything else once there is room.
#pragma once

#include <stdint.h>

#include "avc/app/device_error.hpp"
#include "avc/app/frame_codec.hpp"
#include "avc/hal/hal.hpp"
#include "avc/protocol.h"

namespace avc {

class RequestHandler {
public:
    // A new request (never a retransmission of one already answered or in hand).
    virtual void on_request(const Frame& request) = 0;

protected:
    ~RequestHandler() = default;
};

// What an answer needs of its request, kept while it is deferred.
struct RequestId {
    uint16_t seq;
    uint8_t command;
    uint32_t crc;
};

class LinkServer {
public:
    static constexpr int kAnswers = 4;
    static constexpr uint32_t kReserve = 2u * AVC_LINK_MAX_ENCODED;  // stream and events never take this
    static constexpr uint32_t kMaxRxPerPoll = 4096;

    // The ring's size must be a power of two holding the reserve and one more frame;
    // false (and nothing ever sent) otherwise.
    bool init(hal::ByteLink& link, uint8_t* tx_buffer, uint32_t tx_capacity);
    // Bytes that arrived: damaged frames counted and reported by event; retransmissions
    // answered from the cache; new requests handed to handler.
    void receive(RequestHandler& handler);

    static RequestId id_of(const Frame& f) { return RequestId{f.header.seq, f.header.command, f.crc}; }
    // The one answer to a request (now, or later for a deferred one).
    void answer(const RequestId& request, uint8_t status, const void* payload, uint32_t size);
    void answer_error(const RequestId& request, uint8_t status, const DeviceError& e);
    // The answer comes later (a change applied by the sample loop): until then a
    // retransmission of the request is not answered (the answer is on its way).
    void defer(const RequestId& request);

    // Unsolicited frames; false (and counted) when the ring is short of room.
    bool event(uint8_t command, uint8_t status, const void* payload, uint32_t size);
    bool stream(const void* payload, uint32_t size);

    // Waiting answers first, then the ring, as far as the link takes it now.
    void flush();

    // A request whose payload size is wrong for its command, or an unknown command.
    void note_length_error() { ++counters_.rx_length_errors; }
    void note_unknown_command() { ++counters_.rx_unknown_commands; }

    const avc_link_counters_t& counters() const { return counters_; }
    void reset_counters();

private:
    enum class Slot : uint8_t { kEmpty, kInHand, kDeferred, kAnswered };
    struct Answer {
        Slot state;
        bool unsent;  // answered, but not in the ring yet (no room then)
        uint16_t seq;
        uint32_t crc;
        uint32_t size;
        uint8_t bytes[AVC_LINK_MAX_ENCODED];
    };

    Answer* find(uint16_t seq, uint32_t crc);
    Answer* claim(uint16_t seq, uint32_t crc);
    bool send(uint8_t kind, uint8_t command, uint8_t status, uint16_t ack, const void* payload, uint32_t size,
              uint32_t reserve, uint8_t* encoded, uint32_t* encoded_size);
    bool queue_bytes(const uint8_t* data, uint32_t size, uint32_t reserve);
    void send_waiting_answers();

    hal::ByteLink* link_ = nullptr;
    uint8_t* tx_ = nullptr;
    uint32_t capacity_ = 0;
    uint32_t head_ = 0;
    uint32_t tail_ = 0;
    uint16_t tx_seq_ = 0;
    uint16_t rx_last_seq_ = 0;
    bool rx_seen_ = false;
    uint32_t bad_frames_ = 0;
    uint32_t next_victim_ = 0;
    FrameDecoder decoder_;
    avc_link_counters_t counters_{};
    Answer answers_[kAnswers] = {};
};

}  // namespace avc
