// libFuzzer target: arbitrary bytes into the link's frame decoder. Every frame it yields
// must be self-consistent (length within the frame, known version); nothing may crash,
// hang or read out of bounds (ASan, UBSan).
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

#include "avc/app/cobs.hpp"
#include "avc/app/frame_codec.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    avc::FrameDecoder decoder;
    for (size_t i = 0; i < size; ++i) {
        if (decoder.push(data[i]) == avc::FrameResult::kFrame) {
            const avc::Frame& f = decoder.frame();
            if (f.header.version != AVC_PROTOCOL_VERSION || f.header.length > AVC_LINK_MAX_PAYLOAD) abort();
            volatile uint8_t sink = 0;
            for (uint16_t k = 0; k < f.header.length; ++k) sink = sink ^ f.payload[k];
            (void)sink;
        }
    }
    // The raw COBS decoder on the same bytes, into a buffer that may be too small.
    uint8_t out[512];
    (void)avc::cobs_decode(data, size, out, sizeof(out));
    return 0;
}
