// libFuzzer target: arbitrary bytes as a log file. The scanner must walk it to the end,
// every record it reports must lie inside the file with a matching CRC.
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

#include "avc/app/crc32.hpp"
#include "avc/app/log_writer.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    uint64_t offset = 0;
    avc_log_scan_t s;
    uint64_t records = 0;
    while (avc::log_scan(data, size, offset, &s)) {
        const uint64_t end = s.offset + sizeof(avc_log_record_header_t) + s.length + 4u;
        if (s.offset < offset || end > size || s.length > AVC_LOG_MAX_RECORD) abort();
        const uint64_t body = sizeof(avc_log_record_header_t) + s.length;
        if (avc::crc32(data + s.offset, body) != avc::get_le32(data + s.offset + body)) abort();
        offset = end;
        if (++records > size) abort();  // progress is guaranteed: no record is empty
    }
    return 0;
}
