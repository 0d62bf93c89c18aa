#include "avc/app/device_error.hpp"

#include <string.h>

#include "avc/controller.hpp"

namespace avc {

namespace {

// Appends src to dst (capacity size, always terminated); returns the new length.
size_t append(char* dst, size_t at, size_t size, const char* src) {
    for (; src != nullptr && *src != '\0' && at + 1 < size; ++src) dst[at++] = *src;
    dst[at] = '\0';
    return at;
}

}  // namespace

DeviceError core_error(int32_t code, const avc_error_t& err) {
    DeviceError e;
    e.code = code;
    e.index = err.index;
    e.field = err.field != nullptr ? err.field : "configuration";
    const bool table = strncmp(e.field, "secondary_path", 14) == 0 || strncmp(e.field, "transmissibility", 16) == 0;
    e.section = table ? nullptr : "controller";
    e.reason = error_name(code);
    e.has_range = err.has_range != 0;
    e.lo = err.lo;
    e.hi = err.hi;
    return e;
}

void pack_error(const DeviceError& e, avc_msg_config_error_t* out) {
    memset(out, 0, sizeof(*out));
    out->code = e.code;
    out->index = e.index;
    out->has_range = e.has_range ? 1u : 0u;
    out->lo = e.lo;
    out->hi = e.hi;
    size_t at = 0;
    if (e.section != nullptr) {
        at = append(out->field, at, sizeof(out->field), e.section);
        at = append(out->field, at, sizeof(out->field), ".");
    }
    append(out->field, at, sizeof(out->field), e.field);
    append(out->reason, 0, sizeof(out->reason), e.reason);
}

}  // namespace avc
