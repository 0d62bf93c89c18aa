// Why the board refused a request: the field in full, a reason, the allowed range when
// the field has one. Packed into avc_msg_config_error_t for the host.
#pragma once

#include <stdint.h>

#include "avc/config.h"
#include "avc/protocol.h"

namespace avc {

struct DeviceError {
    int32_t code = 0;  // AVC_ERR_* of the core, or 0
    int32_t index = -1;
    const char* section = nullptr;  // "controller", "board", ...: the field's full name is section.field
    const char* field = nullptr;
    const char* reason = nullptr;
    bool has_range = false;
    float lo = 0.0f;
    float hi = 0.0f;
};

inline DeviceError field_error(const char* field, const char* reason) {
    DeviceError e;
    e.field = field;
    e.reason = reason;
    return e;
}

inline DeviceError range_error(const char* field, float lo, float hi, const char* reason = nullptr) {
    DeviceError e;
    e.field = field;
    e.reason = reason;
    e.has_range = true;
    e.lo = lo;
    e.hi = hi;
    return e;
}

// The core's verdict on a controller configuration: its fields are in section
// "controller" (the tables keep their own names, secondary_path and transmissibility).
DeviceError core_error(int32_t code, const avc_error_t& err);

void pack_error(const DeviceError& e, avc_msg_config_error_t* out);

}  // namespace avc
