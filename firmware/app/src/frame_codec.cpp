#include "avc/app/frame_codec.hpp"

#include <string.h>

#include "avc/app/cobs.hpp"
#include "avc/app/crc32.hpp"

namespace avc {

static_assert(sizeof(avc_frame_header_t) == AVC_LINK_HEADER_SIZE, "header layout");
static_assert(AVC_LINK_MAX_FRAME == AVC_LINK_HEADER_SIZE + AVC_LINK_MAX_PAYLOAD + AVC_LINK_CRC_SIZE, "frame size");
static_assert(AVC_LINK_MAX_ENCODED >= cobs_max_encoded(AVC_LINK_MAX_FRAME) + 1, "encoded size");

FrameResult FrameDecoder::push(uint8_t byte) {
    if (byte != 0) {
        if (fill_ < sizeof(encoded_)) {
            encoded_[fill_++] = byte;
        } else {
            overflow_ = true;  // keep discarding until the delimiter
        }
        return FrameResult::kNone;
    }
    return finish();
}

FrameResult FrameDecoder::finish() {
    const size_t fill = fill_;
    const bool overflow = overflow_;
    reset();
    if (fill == 0 && !overflow) return FrameResult::kNone;  // idle delimiters are allowed
    error_ = AVC_LINK_ERR_COBS;
    if (overflow) return FrameResult::kError;
    const long n = cobs_decode(encoded_, fill, decoded_, sizeof(decoded_));
    if (n < 0) return FrameResult::kError;
    const size_t size = static_cast<size_t>(n);
    if (size < AVC_LINK_HEADER_SIZE + AVC_LINK_CRC_SIZE) {
        error_ = AVC_LINK_ERR_LENGTH;
        return FrameResult::kError;
    }
    const size_t body = size - AVC_LINK_CRC_SIZE;
    if (crc32(decoded_, body) != get_le32(decoded_ + body)) {
        error_ = AVC_LINK_ERR_CRC;
        return FrameResult::kError;
    }
    memcpy(&frame_.header, decoded_, sizeof(frame_.header));
    if (frame_.header.version != AVC_PROTOCOL_VERSION) {
        error_ = AVC_LINK_ERR_VERSION;
        return FrameResult::kError;
    }
    if (frame_.header.length != body - AVC_LINK_HEADER_SIZE) {
        error_ = AVC_LINK_ERR_LENGTH;
        return FrameResult::kError;
    }
    frame_.payload = decoded_ + AVC_LINK_HEADER_SIZE;
    frame_.crc = get_le32(decoded_ + body);
    error_ = 0;
    return FrameResult::kFrame;
}

size_t encode_frame(const avc_frame_header_t& header, const uint8_t* payload, size_t size, uint8_t* out) {
    if (size > AVC_LINK_MAX_PAYLOAD) return 0;
    uint8_t raw[AVC_LINK_MAX_FRAME];
    avc_frame_header_t h = header;
    h.length = static_cast<uint16_t>(size);
    memcpy(raw, &h, sizeof(h));
    if (size > 0) memcpy(raw + AVC_LINK_HEADER_SIZE, payload, size);
    const size_t body = AVC_LINK_HEADER_SIZE + size;
    put_le32(raw + body, crc32(raw, body));
    const size_t n = cobs_encode(raw, body + AVC_LINK_CRC_SIZE, out);
    out[n] = 0;
    return n + 1;
}

}  // namespace avc
