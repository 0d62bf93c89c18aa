#include "avc/app/sample_loop.hpp"

#include <math.h>

namespace avc {

void SampleLoop::init(const SampleLoopConfig& cfg, Ad7928& adc, Mcp4922& dac, Controller& controller,
                      hal::Clock& clock, SampleQueue& queue) {
    cfg_ = cfg;
    adc_ = &adc;
    dac_ = &dac;
    controller_ = &controller;
    clock_ = &clock;
    queue_ = &queue;
    status_ = SampleLoopStatus{};
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) bias_[s] = cfg.bias_v;
    bias_alpha_ = 1.0f - expf(-1.0f / (cfg.bias_time_s * cfg.fs_hz));
    volts_per_code_ = cfg.adc_vref_v / 4096.0f;  // AD7928: 1 LSB = REFIN / 4096
    budget_cycles_ = static_cast<uint32_t>(static_cast<float>(clock.cycles_per_second()) / cfg.fs_hz);
    started_ = false;
    output_shut_ = true;
    operating_point_countdown_ = 0;
    host_posted_ = false;
}

// The tracker each sample, hold or not (its queues keep draining); the controller's
// operating point every few samples, or at once when the gear changed, and only while the
// interrupt owns the controller (configured, not held for the main loop).
void SampleLoop::follow_speed(bool hold, bool use_controller) {
    if (op_posted_.load(std::memory_order_acquire) && op_posted_.exchange(false, std::memory_order_acq_rel)) {
        const float rpm = op_rpm_.load(std::memory_order_relaxed);
        const int32_t gear = op_gear_.load(std::memory_order_relaxed);
        const uint32_t flags = op_flags_.load(std::memory_order_relaxed);
        if (flags & AVC_RPM_GEAR_ONLY) {
            speed_->set_gear(gear);
        } else {
            speed_->set_host(rpm, (flags & AVC_RPM_KEEP_GEAR) ? speed_->gear() : gear);
        }
        host_posted_ = true;
    }
    speed_->update();
    if (hold) return;  // a loss stays pending until the main loop hands the controller back
    const bool lost = speed_->take_lost();
    if (!use_controller) return;  // unconfigured: nothing to fault, nothing to follow
    if (lost) controller_->fade_out(AVC_FAULT_SPEED_LOST);
    // Not valid (lost, or not yet locked): the last operating point stands, so a fade
    // runs on the frequencies it had and nothing jumps.
    if (speed_->source() != AVC_SPEED_HOST && !speed_->valid()) return;
    // Host source: the configuration's initial rpm and gear stand until the host posts.
    if (speed_->source() == AVC_SPEED_HOST && !host_posted_) return;
    const int32_t gear = speed_->gear_known() ? speed_->gear() : controller_->gear();
    if (operating_point_countdown_ > 0 && gear == controller_->gear()) {
        --operating_point_countdown_;
        return;
    }
    operating_point_countdown_ = kOperatingPointSamples - 1u;
    const float rpm = speed_->rpm_now();
    if (rpm != controller_->rpm() || gear != controller_->gear()) controller_->set_operating_point(rpm, gear);
}

void SampleLoop::fail_bus() {
    ++status_.bus_timeouts;
    latch_bus_fault();
    shut_output();
}

void SampleLoop::latch_bus_fault() {
    status_.bus_fault = true;
    controller_->raise_fault(AVC_FAULT_BUS);
    if (identifier_ != nullptr) identifier_->abort();  // its correlation would take zeros or a dead output
}

// Shutdown words to the DAC, once. If it is the DAC's own bus that failed, the amplifier
// input keeps its last latched code; the next samples try again until the words get through.
void SampleLoop::shut_output() {
    if (output_shut_) return;
    if (dac_->shutdown()) {
        output_shut_ = true;
        ++status_.dac_shutdowns;
        return;
    }
    ++status_.bus_timeouts;
    latch_bus_fault();
}

// Every DAC write of the sample path: none while a bus fault is latched.
bool SampleLoop::write_dac(uint16_t code0, uint16_t code1) {
    if (status_.bus_fault) return false;
    if (cfg_.pipelined ? dac_->queue(code0, code1) : dac_->write(code0, code1)) {
        output_shut_ = false;
        return true;
    }
    fail_bus();
    return false;
}

// The pipelined buses' part of a sample: latch what the previous sample queued, take the
// frames it started, start this sample's. The first sample (and the one after a failed
// bus) reads at once instead.
uint32_t SampleLoop::exchange_pipelined(uint16_t* codes) {
    bool ldac_low = false;
    if (dac_->queued()) {
        ldac_low = dac_->latch_begin();
        if (!ldac_low) fail_bus();
    }
    const uint32_t bad = adc_->in_flight() ? adc_->collect(codes) : adc_->read(codes);
    if (!(bad & Ad7928::kBusFailed)) adc_->start();
    if (ldac_low) dac_->latch_end();  // tLD counted from the latch, the ADC work in between
    return bad;
}

void SampleLoop::on_sample(uint32_t tick) {
    // Odd while this sample runs: the main loop's read_consistent() copies again.
    const uint32_t sequence = sequence_.load(std::memory_order_relaxed);
    sequence_.store(sequence + 1u, std::memory_order_relaxed);
    std::atomic_thread_fence(std::memory_order_release);
    const uint32_t start = clock_->cycles();
    if (started_ && tick != last_tick_ + 1u) status_.missed_ticks += tick - last_tick_ - 1u;
    started_ = true;
    last_tick_ = tick;
    status_.last_tick = tick;

    SampleRecord record{};
    record.tick = tick;
    const uint32_t bad = cfg_.pipelined ? exchange_pipelined(record.adc) : adc_->read(record.adc);
    record.bad_channels = static_cast<uint8_t>(bad);
    if (bad != 0) ++status_.flagged_samples;
    if (bad & Ad7928::kBusFailed) fail_bus();
    if (status_.bus_fault) shut_output();  // a shutdown the DAC's stalled bus did not take

    // Sensor volts for every mapped sensor, configured controller or not (the
    // identification needs them before any configuration exists).
    const int ns = cfg_.n_sensors;
    const bool hold = hold_.load(std::memory_order_acquire);
    const bool use_controller = !hold && controller_->configured();
    const avc_config_t& cc = controller_->config();
    const float rail_low = use_controller ? cc.sensor_rail_low_v : -cfg_.bias_v;
    const float rail_high = use_controller ? cc.sensor_rail_high_v : cfg_.adc_vref_v - cfg_.bias_v;
    float e[AVC_MAX_SENSORS];
    for (int s = ns; s < AVC_MAX_SENSORS; ++s) e[s] = 0.0f;
    const float volts_per_code = volts_per_code_;
    const float bias_alpha = bias_alpha_;
    const uint8_t* channel = cfg_.sensor_channel;
    float* __restrict bias = bias_;
    for (int s = 0; s < ns; ++s) {
        const uint32_t ch = channel[s];
        const uint32_t code = record.adc[ch];
        // One test for the rare cases: a flagged frame, or a code at a rail (0 or 4095).
        if ((((bad >> ch) & 1u) | static_cast<uint32_t>(code - 1u >= 4094u)) != 0u) {
            if (bad & (1u << ch)) {
                e[s] = 0.0f;  // a flagged frame carries no information: zero gradient, never used
            } else {
                // At a rail: hand the controller its configured rail so its stuck-sensor
                // detector sees it, whatever the bias estimate has drifted to.
                e[s] = code == 0u ? rail_low : rail_high;
            }
            continue;
        }
        const float v = (static_cast<float>(code) + 0.5f) * volts_per_code;  // mid-code
        const float b = bias[s] + bias_alpha * (v - bias[s]);
        bias[s] = b;
        e[s] = v - b;
    }

    if (speed_ != nullptr) follow_speed(hold, use_controller);

    uint16_t codes[AVC_MAX_ACTUATORS] = {0, 0};
    if (hold) {
        held_generation_.store(hold_generation_.load(std::memory_order_acquire), std::memory_order_release);
        codes[0] = hold_codes_[0];
        codes[1] = hold_codes_[1];
        write_dac(codes[0], codes[1]);
    } else {
        // Plain loads first: the read-modify-write runs only when the main loop posted.
        if (action_.load(std::memory_order_acquire) != kNoAction) {
            const uint8_t action = action_.exchange(kNoAction, std::memory_order_acq_rel);
            if (action == kEnable) controller_->enable();
            if (action == kDisable) controller_->disable();
            if (action == kClearFaults) {
                controller_->clear_faults();
                status_.bus_fault = false;
            }
        }
        if (identifier_ != nullptr && identifier_->step(e, codes)) {
            write_dac(codes[0], codes[1]);
        } else if (use_controller) {
            controller_->step(e, nullptr, codes);
            const int32_t state = controller_->state();
            record.controller_state = static_cast<uint8_t>(state);
            // Idle and arming hold V_DC (the core's output then); only a fault shuts down.
            if (state == AVC_STATE_FAULTED) {
                shut_output();
            } else {
                write_dac(codes[0], cc.n_actuators > 1 ? codes[1] : 0u);
            }
        }
    }
    record.dac[0] = codes[0];
    record.dac[1] = codes[1];
    if (use_controller) {
        record.rpm = controller_->rpm();
        record.gear = static_cast<uint8_t>(controller_->gear());
    } else if (speed_ != nullptr) {
        record.rpm = speed_->rpm_now();
        record.gear = static_cast<uint8_t>(speed_->gear());
    }
    queue_->push(record);

    ++status_.samples;
    const uint32_t cycles = clock_->cycles() - start;
    status_.last_cycles = cycles;
    status_.total_cycles += cycles;
    if (cycles > status_.max_cycles) status_.max_cycles = cycles;
    if (cycles > budget_cycles_) ++status_.late_samples;
    std::atomic_thread_fence(std::memory_order_release);
    sequence_.store(sequence + 2u, std::memory_order_release);
}

void SampleLoop::post_operating_point(float rpm, int32_t gear, uint32_t flags) {
    op_rpm_.store(rpm, std::memory_order_relaxed);
    op_gear_.store(gear, std::memory_order_relaxed);
    op_flags_.store(flags, std::memory_order_relaxed);
    op_posted_.store(true, std::memory_order_release);
}

void SampleLoop::request_hold(uint16_t code0, uint16_t code1) {
    hold_codes_[0] = code0;
    hold_codes_[1] = code1;
    hold_generation_.store(hold_generation_.load(std::memory_order_relaxed) + 1u, std::memory_order_release);
    hold_.store(true, std::memory_order_release);
}

}  // namespace avc
