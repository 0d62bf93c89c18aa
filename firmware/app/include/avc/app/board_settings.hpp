// The board's own settings (avc_board_config_t: rate, channel map, conditioning, log
// blocks): defaults, physical ranges, and the sample loop's view of them.
#pragma once

#include "avc/app/device_error.hpp"
#include "avc/app/sample_loop.hpp"
#include "avc/log_format.h"
#include "avc/protocol.h"

namespace avc {

avc_board_config_t default_board_config();
// Checks every field against its range; on error says which and why.
bool validate_board_config(const avc_board_config_t& b, DeviceError* error);
// The speed source's settings (part of the above), named board.speed.*.
bool validate_speed_config(const avc_speed_config_t& s, DeviceError* error);
SampleLoopConfig sample_loop_config(const avc_board_config_t& b);

}  // namespace avc
