// Link framing (shared/avc/protocol.h): COBS(header | payload | crc32) 0x00.
// FrameDecoder takes bytes as they arrive and yields checked frames; every damaged
// frame is counted by its reason and costs that frame only (the next 0x00 resyncs).
// encode_frame builds one frame into a caller's buffer. No heap.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "avc/protocol.h"

namespace avc {

struct Frame {
    avc_frame_header_t header;
    const uint8_t* payload;  // valid until the next push()
    uint32_t crc;            // of header | payload: tells a retransmission from a new frame
};

enum class FrameResult : uint8_t { kNone, kFrame, kError };

class FrameDecoder {
public:
    void reset() { fill_ = 0; overflow_ = false; }
    // One byte in. kFrame: frame() holds a checked frame. kError: error() says why
    // (AVC_LINK_ERR_COBS, _CRC, _VERSION, _LENGTH).
    FrameResult push(uint8_t byte);
    const Frame& frame() const { return frame_; }
    uint8_t error() const { return error_; }

private:
    FrameResult finish();
    uint8_t encoded_[AVC_LINK_MAX_ENCODED];
    uint8_t decoded_[AVC_LINK_MAX_FRAME];
    size_t fill_ = 0;
    bool overflow_ = false;
    uint8_t error_ = 0;
    Frame frame_{};
};

// Encodes header (length taken from size) and payload, with the delimiter. Returns the
// bytes written to out (capacity AVC_LINK_MAX_ENCODED), or 0 if the payload is too long.
size_t encode_frame(const avc_frame_header_t& header, const uint8_t* payload, size_t size, uint8_t* out);

}  // namespace avc
