// On-board secondary-path identification by stepped sine with synchronous demodulation
// (docs/TOOLS.md section 1): at each frequency the actuator is driven with A cos(theta), the
// loop waits settle_s, then correlates the drive and every sensor with e^{-j theta} over
// a whole number of periods; H = (sum e e^{-j theta}) / (sum u e^{-j theta}).
// Drive and sensors are taken where the controller takes them (sensor volts after bias
// removal, drive in amplifier volts around v_dc), so H is in the controller's own
// convention, loop delay included, and can be handed to it unchanged.
//
// start() runs in the main loop while the identifier is idle; step() runs in the sample
// interrupt. The hand-over is one atomic state word.
#pragma once

#include <stdint.h>

#include <atomic>

#include "avc/app/device_error.hpp"
#include "avc/protocol.h"

namespace avc {

// A complex table laid out as avc_table_t expects: [point][row][col].
template <int MaxCells>
struct TableBuffer {
    float freqs_hz[AVC_MAX_TABLE_POINTS];
    float re[AVC_MAX_TABLE_POINTS * MaxCells];
    float im[AVC_MAX_TABLE_POINTS * MaxCells];
    uint16_t n_points;
    uint8_t rows;
    uint8_t cols;
    avc_table_t view() const { return avc_table_t{n_points, freqs_hz, re, im}; }
};
using PathTable = TableBuffer<AVC_MAX_SENSORS * AVC_MAX_ACTUATORS>;
using ScalarTable = TableBuffer<1>;

class Identifier {
public:
    // Validates the request; on success the result goes to table (column actuator;
    // other columns are kept when the frequency grid is unchanged, else zeroed).
    // Returns AVC_LINK_OK, or AVC_LINK_ERR_RANGE / _STATE with error saying why.
    uint8_t start(const avc_msg_ident_t& request, int n_sensors, float fs_hz, PathTable& table,
                  DeviceError* error);
    void abort() { abort_.store(true, std::memory_order_release); }

    // Sample interrupt: e[n_sensors] in volts. Writes both DAC codes and returns true
    // while running; false (codes untouched) otherwise.
    bool step(const float* e, uint16_t* codes);

    uint8_t state() const { return state_.load(std::memory_order_acquire); }
    avc_msg_ident_status_t status() const;

private:
    void begin_point();
    uint16_t code_for(float volts) const;

    avc_msg_ident_t req_{};
    PathTable* table_ = nullptr;
    int ns_ = 0;
    float fs_ = 0.0f;
    uint64_t phase_ = 0;
    uint64_t increment_ = 0;
    uint32_t counter_ = 0;
    uint32_t settle_samples_ = 0;
    uint32_t measure_samples_ = 0;
    uint16_t idle_code_ = 0;
    float acc_re_[AVC_MAX_SENSORS] = {};
    float acc_im_[AVC_MAX_SENSORS] = {};
    float in_re_ = 0.0f;
    float in_im_ = 0.0f;
    std::atomic<uint16_t> point_{0};
    std::atomic<uint8_t> state_{AVC_IDENT_IDLE};
    std::atomic<bool> abort_{false};
};

}  // namespace avc
