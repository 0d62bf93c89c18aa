// The per-sample path, run from the sample interrupt: read every sensor frame from the
// AD7928, convert and remove the tracked bias, run the controller, write both MCP4922
// channels and latch them, hand the sample to the ring. Late and missed interrupts are
// counted, never hidden; the cycles each sample took are measured with the clock.
// A bus transfer that does not complete in time (a stalled LPSPI) shuts the output down
// at once and keeps it shut, in every state (idle, identifying, controlling), until the
// faults are cleared; acquisition goes on trying.
//
// The speed and gear: a SpeedTracker (tachometer, CAN, or what the host posts) is updated
// every sample; every kOperatingPointSamples (1 ms at 20 kHz) and at once on a gear change
// the controller gets the tracked operating point, so the harmonics follow a ramp in small
// steps while their phase accumulators run on (no step in the reference). A source that
// is lost raises AVC_FAULT_SPEED_LOST (the controller fades out). Without a tracker (the
// batch simulator) the controller keeps what it is given.
//
// The main loop reads the interrupt's state (status counters, the controller's status
// and coefficients) only through read_consistent(): a sequence count that is odd while a
// sample is being processed makes the reader copy again, so a 64-bit counter or a set of
// fields is never seen half-updated.
#pragma once

#include <stdint.h>

#include <atomic>

#include "avc/app/identifier.hpp"
#include "avc/app/sample_ring.hpp"
#include "avc/app/speed_tracker.hpp"
#include "avc/controller.hpp"
#include "avc/drivers/ad7928.hpp"
#include "avc/drivers/mcp4922.hpp"
#include "avc/hal/hal.hpp"

namespace avc {

struct SampleLoopConfig {
    float fs_hz = 20000.0f;
    uint8_t adc_channels = 8;                    // frames per sample
    uint8_t n_sensors = 8;                       // sensors converted to volts (bias tracked)
    uint8_t sensor_channel[AVC_MAX_SENSORS] = {0, 1, 2, 3, 4, 5, 6, 7};  // channel map
    float adc_vref_v = 2.5f;                     // REFIN: code 4095 = vref (RANGE = 1)
    float bias_v = 1.65f;                        // starting estimate of the conditioning bias
    float bias_time_s = 2.0f;                    // bias tracker time constant
    // Pipelined buses: the interrupt latches the DAC words the previous sample queued,
    // collects the ADC frames the previous sample started, starts this sample's frames
    // and computes on the previous sample's data while they are on the wire; its DAC words
    // are queued and latched at the next tick. Nothing waits for a bus, and both outputs
    // change exactly at the tick, at the price of two samples more loop latency
    // (kPipelineDelaySamples): the controller's table must hold them (an identification
    // on the board does). Off: the interrupt reads, computes, writes and latches in one go.
    bool pipelined = false;
};

// Samples of loop latency the pipelined buses add: the ADC data a step uses is one sample
// old, and the words it computes are latched one sample later.
constexpr int32_t kPipelineDelaySamples = AVC_PIPELINE_DELAY_SAMPLES;

struct SampleLoopStatus {
    uint64_t samples;
    uint32_t missed_ticks;     // sample periods with no interrupt (overruns)
    uint32_t late_samples;     // samples whose path took longer than one period
    uint32_t last_cycles;
    uint32_t max_cycles;
    uint64_t total_cycles;
    uint32_t flagged_samples;  // samples with at least one channel-ID mismatch
    uint32_t dac_shutdowns;
    uint32_t bus_timeouts;     // ADC or DAC transfers that did not complete in time
    uint32_t last_tick;
    bool bus_fault;            // a bus failed: the DAC stays shut down until faults are cleared
};

class SampleLoop {
public:
    void init(const SampleLoopConfig& cfg, Ad7928& adc, Mcp4922& dac, Controller& controller,
              hal::Clock& clock, SampleQueue& queue);
    // The interrupt body; tick is the timer's period count.
    void on_sample(uint32_t tick);
    // Static trampoline for hal::SampleTimer.
    static void handler(void* context, uint32_t tick) { static_cast<SampleLoop*>(context)->on_sample(tick); }
    // Main-loop side. The interrupt owns the controller while it runs; the main loop
    // changes it only through these, so no call ever races a step():
    //  - post_rpm / post_action: picked up at the start of the next sample;
    //  - request_hold(codes): from the next sample on the controller is not stepped and
    //    the DAC holds codes (V_DC); once held() is true the main loop may configure
    //    the controller, then release_hold(). Acquisition never pauses.
    enum Action : uint8_t { kNoAction = 0, kEnable, kDisable, kClearFaults };
    // The host's speed and gear (AVC_RPM_* flags: only the gear, or keep the gear). Taken
    // by the tracker at the next sample; for other sources only the gear counts.
    void post_operating_point(float rpm, int32_t gear, uint32_t flags);
    // One action at a time: false while the previous one waits for the interrupt.
    bool post_action(Action a) {
        uint8_t none = kNoAction;
        return action_.compare_exchange_strong(none, a, std::memory_order_acq_rel);
    }
    bool action_pending() const { return action_.load(std::memory_order_acquire) != kNoAction; }
    void request_hold(uint16_t code0, uint16_t code1);
    bool held() const {
        return held_generation_.load(std::memory_order_acquire) == hold_generation_.load(std::memory_order_relaxed);
    }
    void release_hold() { hold_.store(false, std::memory_order_release); }
    // While an identification runs, it drives the DAC instead of the controller.
    void attach_identifier(Identifier* identifier) { identifier_ = identifier; }
    // The speed source (while the timer is stopped, or before it starts).
    void attach_speed(SpeedTracker* speed) { speed_ = speed; }
    const SpeedTracker* speed() const { return speed_; }
    static constexpr uint32_t kOperatingPointSamples = 20;

    // Main loop: copy() runs until it saw one consistent state of the interrupt's data
    // (status, controller, bias). copy must only read.
    template <typename Copy>
    void read_consistent(Copy&& copy) const {
        for (int attempt = 0; attempt < kReadAttempts; ++attempt) {
            // Odd only while a sample is being processed: the board's main loop never sees
            // that (the interrupt runs to its end first); a native harness that runs the
            // sample path on another thread waits here for it.
            uint32_t before = sequence_.load(std::memory_order_acquire);
            while (before & 1u) before = sequence_.load(std::memory_order_acquire);
            copy();
            std::atomic_thread_fence(std::memory_order_acquire);
            if (sequence_.load(std::memory_order_relaxed) == before) return;
        }
        copy();  // interrupts hit every copy (a load near 100 %): take the last one as it is
    }
    SampleLoopStatus status_snapshot() const {
        SampleLoopStatus out{};
        read_consistent([&] { out = status_; });
        return out;
    }
    // Interrupt side, or when the timer is stopped.
    const SampleLoopStatus& status() const { return status_; }
    uint32_t budget_cycles() const { return budget_cycles_; }
    Mcp4922* dac_driver() const { return dac_; }
    hal::Clock* clock_source() const { return clock_; }
    float bias_v(int sensor) const { return bias_[sensor]; }

private:
    SampleLoopConfig cfg_{};
    Ad7928* adc_ = nullptr;
    Mcp4922* dac_ = nullptr;
    Controller* controller_ = nullptr;
    hal::Clock* clock_ = nullptr;
    SampleQueue* queue_ = nullptr;
    static constexpr int kReadAttempts = 64;
    void fail_bus();
    void latch_bus_fault();
    void shut_output();
    bool write_dac(uint16_t code0, uint16_t code1);
    uint32_t exchange_pipelined(uint16_t* codes);
    SampleLoopStatus status_{};
    std::atomic<uint32_t> sequence_{0};
    float bias_[AVC_MAX_SENSORS] = {};
    float bias_alpha_ = 0.0f;
    float volts_per_code_ = 0.0f;
    uint32_t budget_cycles_ = 0;
    uint32_t last_tick_ = 0;
    bool started_ = false;
    bool output_shut_ = true;
    Identifier* identifier_ = nullptr;
    SpeedTracker* speed_ = nullptr;
    uint32_t operating_point_countdown_ = 0;
    bool host_posted_ = false;  // the configuration's initial operating point holds until the host speaks
    void follow_speed(bool hold, bool use_controller);
    std::atomic<uint8_t> action_{kNoAction};
    // The host's operating point: written by the main loop, then the flag; the interrupt
    // takes the three after seeing the flag (a post overtaking it shows a sample later).
    std::atomic<bool> op_posted_{false};
    std::atomic<float> op_rpm_{0.0f};
    std::atomic<int32_t> op_gear_{0};
    std::atomic<uint32_t> op_flags_{0};
    std::atomic<bool> hold_{false};
    // held() compares generations, so a hold requested while the interrupt is midway
    // through a sample is never mistaken for the previous, already released one.
    std::atomic<uint32_t> hold_generation_{0};
    std::atomic<uint32_t> held_generation_{0};
    uint16_t hold_codes_[AVC_MAX_ACTUATORS] = {};
};

}  // namespace avc
