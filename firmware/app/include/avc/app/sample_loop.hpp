// The per-sample path, run from the sample interrupt: read every sensor frame from the
// AD7928, convert and remove the tracked bias, run the controller, write both MCP4922
// channels and latch them, hand the sample to the ring. Late and missed interrupts are
// counted, never hidden; the cycles each sample took are measured with the clock.
#pragma once

#include <stdint.h>

#include "avc/app/sample_ring.hpp"
#include "avc/controller.hpp"
#include "avc/drivers/ad7928.hpp"
#include "avc/drivers/mcp4922.hpp"
#include "avc/hal/hal.hpp"

namespace avc {

struct SampleLoopConfig {
    float fs_hz = 20000.0f;
    uint8_t adc_channels = 8;                    // frames per sample
    uint8_t sensor_channel[AVC_MAX_SENSORS] = {0, 1, 2, 3, 4, 5, 6, 7};  // channel map
    float adc_vref_v = 2.5f;                     // REFIN: code 4095 = vref (RANGE = 1)
    float bias_v = 1.65f;                        // starting estimate of the conditioning bias
    float bias_time_s = 2.0f;                    // bias tracker time constant
};

struct SampleLoopStatus {
    uint64_t samples;
    uint32_t missed_ticks;     // sample periods with no interrupt (overruns)
    uint32_t late_samples;     // samples whose path took longer than one period
    uint32_t last_cycles;
    uint32_t max_cycles;
    uint64_t total_cycles;
    uint32_t flagged_samples;  // samples with at least one channel-ID mismatch
    uint32_t dac_shutdowns;
};

class SampleLoop {
public:
    void init(const SampleLoopConfig& cfg, Ad7928& adc, Mcp4922& dac, Controller& controller,
              hal::Clock& clock, SampleQueue& queue);
    // The interrupt body; tick is the timer's period count.
    void on_sample(uint32_t tick);
    // Static trampoline for hal::SampleTimer.
    static void handler(void* context, uint32_t tick) { static_cast<SampleLoop*>(context)->on_sample(tick); }
    // Stop driving: DAC shutdown words.
    void stop();

    const SampleLoopStatus& status() const { return status_; }
    float bias_v(int sensor) const { return bias_[sensor]; }

private:
    SampleLoopConfig cfg_{};
    Ad7928* adc_ = nullptr;
    Mcp4922* dac_ = nullptr;
    Controller* controller_ = nullptr;
    hal::Clock* clock_ = nullptr;
    SampleQueue* queue_ = nullptr;
    SampleLoopStatus status_{};
    float bias_[AVC_MAX_SENSORS] = {};
    float bias_alpha_ = 0.0f;
    float volts_per_code_ = 0.0f;
    uint32_t budget_cycles_ = 0;
    uint32_t last_tick_ = 0;
    bool started_ = false;
    bool output_shut_ = true;
};

}  // namespace avc
