// Emulated Cortex-M7 benchmark (QEMU mps2-an500, run with -icount shift=0): the same
// controller, drivers and sample loop the board runs, with an SPI peer that replays
// AD7928 result frames in place of the chips. Prints one JSON object per line:
//   calibration: instructions and SysTick ticks of a loop of known length
//   per config: ticks for N controller steps, for N empty loop iterations (baseline),
//   for N full sample-interrupt paths and N empty ones around the same measuring (its
//   baseline), and for the peer's share of those paths (called through the bus interface).
// SysTick counts the 25 MHz system clock while -icount shift=0 advances virtual time by
// 1 ns per instruction, so ticks times (calibrated) 40 is an exact instruction count.
// Exit code 0 only if every controller ran without faults and no sample was flagged.
#include <math.h>
#include <stdint.h>

#include "avc/app/board_settings.hpp"
#include "avc/app/sample_loop.hpp"
#include "avc/app/speed_tracker.hpp"
#include "avc/controller.hpp"
#include "semihost.hpp"

namespace {

constexpr float kFs = 20000.0f;
constexpr uint32_t kSamples = 4000;
constexpr uint32_t kWarmup = 1000;
constexpr int kBufferSamples = 256;

volatile uint32_t* const kSysTickCsr = reinterpret_cast<volatile uint32_t*>(0xE000E010u);
volatile uint32_t* const kSysTickRvr = reinterpret_cast<volatile uint32_t*>(0xE000E014u);
volatile uint32_t* const kSysTickCvr = reinterpret_cast<volatile uint32_t*>(0xE000E018u);

void systick_start() {
    *kSysTickRvr = 0x00FFFFFFu;
    *kSysTickCvr = 0;
    *kSysTickCsr = 5u;  // enable, processor clock, no interrupt
}
inline uint32_t systick() { return *kSysTickCvr; }
inline uint32_t ticks_between(uint32_t start, uint32_t end) { return (start - end) & 0x00FFFFFFu; }

// Replays AD7928 result frames (correct channel IDs, codes around the 1.65 V bias).
class ReplayAdcBus final : public avc::hal::SpiBus {
public:
    void fill() {
        for (int k = 0; k < kBufferSamples; ++k) {
            for (int ch = 0; ch < 8; ++ch) {
                const float x = 200.0f * sinf(6.2831853f * 2500.0f * static_cast<float>(k) / kFs +
                                              0.7f * static_cast<float>(ch));
                const uint16_t code = static_cast<uint16_t>(2703 + static_cast<int>(x));
                frames_[k][ch] = static_cast<uint16_t>((ch << 12) | code);
            }
        }
    }
    bool transfer16(uint8_t, const uint16_t*, uint16_t* in, uint32_t frames) override {
        const uint16_t* src = frames_[position_];
        position_ = (position_ + 1) & (kBufferSamples - 1);
        if (in == nullptr) return true;
        for (uint32_t i = 0; i < frames; ++i) in[i] = src[i];
        return true;
    }
    // The FIFO form: the words are taken at the start (as the LPSPI's receive FIFO fills on
    // its own) and read out at the finish.
    bool start16(uint8_t, const uint16_t*, uint32_t frames, bool) override {
        queued_ = frames;
        transfer16(0, nullptr, held_, frames);
        return true;
    }
    bool finish16(uint16_t* in) override {
        const uint32_t frames = queued_;
        queued_ = 0;
        if (in != nullptr) {
            for (uint32_t i = 0; i < frames; ++i) in[i] = held_[i];
        }
        return frames != 0;
    }

private:
    uint16_t frames_[kBufferSamples][8] = {};
    int position_ = 0;
    uint16_t held_[8] = {};
    uint32_t queued_ = 0;
};

// Takes DAC words like the data register of a write-only SPI bus.
class SinkDacBus final : public avc::hal::SpiBus {
public:
    bool transfer16(uint8_t, const uint16_t* out, uint16_t*, uint32_t frames) override {
        for (uint32_t i = 0; i < frames; ++i) last_ = out[i];
        return true;
    }
    bool start16(uint8_t, const uint16_t* out, uint32_t frames, bool) override {
        queued_ = frames;
        return transfer16(0, out, nullptr, frames);
    }
    bool finish16(uint16_t*) override {
        const bool ok = queued_ != 0;
        queued_ = 0;
        return ok;
    }
    volatile uint16_t last_ = 0;
    uint32_t queued_ = 0;
};

class Pin final : public avc::hal::DigitalOut {
public:
    void write(bool high) override { level_ = high; }
    volatile bool level_ = true;
};

class SysTickClock final : public avc::hal::Clock {
public:
    uint32_t cycles() override { return 0u - systick(); }  // SysTick counts down
    uint32_t cycles_per_second() const override { return 25000000u; }
    // Spins on SysTick like the board's DWT delay (under -icount that costs about one
    // instruction per nanosecond waited, close to the board's cycles of polling).
    void delay_ns(uint32_t ns) override {
        const uint32_t ticks = (ns * 25u + 999u) / 1000u;
        const uint32_t start = cycles();
        while (cycles() - start < ticks) {
        }
    }
};

// The speed inputs of a CAN bench: a 24 MHz timebase advanced per sample, and a speed
// frame every 10 ms (the default layout: 16 bits Intel from bit 0 at 0.25 1/min).
class SampleTimebase final : public avc::hal::Timebase {
public:
    uint32_t now() override { return ticks; }
    uint32_t hz() const override { return 24000000u; }
    uint32_t ticks = 0;
};

class BenchCan final : public avc::hal::CanBus {
public:
    bool start(uint32_t) override { return true; }
    bool pop(avc::hal::CanFrame* f) override {
        if (!pending) return false;
        pending = false;
        *f = frame;
        return true;
    }
    uint32_t dropped() override { return 0; }
    uint32_t errors() override { return 0; }
    void send(float rpm, uint32_t ticks) {
        const uint32_t raw = static_cast<uint32_t>(rpm / 0.25f + 0.5f);
        frame = avc::hal::CanFrame{0x100u, ticks, 0, 8, {0, 0}, {static_cast<uint8_t>(raw), static_cast<uint8_t>(raw >> 8)}};
        pending = true;
    }
    avc::hal::CanFrame frame{};
    bool pending = false;
};

struct Case {
    const char* name;
    int algorithm;
    int sensors;
    int actuators;
    int harmonics;
    bool can_speed = false;  // orders of the gear's mesh, the speed tracked from CAN frames
    bool tracking = false;   // online path tracking (short blocks: several fall in the run)
    bool pipelined = false;  // the FIFO bus form: frames overlap the computation
    int update_block = 1;    // samples per coefficient update (block adaptation)
};

constexpr Case kCases[] = {
    {"siso-1", AVC_ALGO_SISO, 1, 1, 1},
    {"simo-7x4x2", AVC_ALGO_SIMO, 7, 2, 4},
    {"switched-7", AVC_ALGO_SWITCHED, 7, 1, 1},
    {"mixed-7", AVC_ALGO_MIXED, 7, 1, 1},
    {"projected-7", AVC_ALGO_PROJECTED, 7, 1, 1},
    {"simo-7x4x2-can", AVC_ALGO_SIMO, 7, 2, 4, true},
    {"siso-1-track", AVC_ALGO_SISO, 1, 1, 1, false, true},
    {"simo-7x4x2-track", AVC_ALGO_SIMO, 7, 2, 4, false, true},
    {"switched-7-track", AVC_ALGO_SWITCHED, 7, 1, 1, false, true},
    {"siso-1-pipelined", AVC_ALGO_SISO, 1, 1, 1, false, false, true},
    {"simo-7x4x2-pipelined", AVC_ALGO_SIMO, 7, 2, 4, false, false, true},
    {"switched-7-pipelined", AVC_ALGO_SWITCHED, 7, 1, 1, false, false, true},
    {"simo-7x4x2-block8-pipelined", AVC_ALGO_SIMO, 7, 2, 4, false, false, true, 8},
    {"simo-7x4x2-block32-pipelined", AVC_ALGO_SIMO, 7, 2, 4, false, false, true, 32},
};

constexpr int kTablePoints = 64;
float g_freqs[kTablePoints];
float g_re[kTablePoints * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS];
float g_im[kTablePoints * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS];
float g_ratio_re[kTablePoints];
float g_ratio_im[kTablePoints];
float g_inputs[kBufferSamples][AVC_MAX_SENSORS];

avc::Controller g_controller;
ReplayAdcBus g_adc_bus;
SinkDacBus g_dac_bus;
Pin g_ldac;
SysTickClock g_clock;
avc::Ad7928 g_adc;
avc::Mcp4922 g_dac;
avc::SampleQueue g_queue;
avc::SampleLoop g_loop;
SampleTimebase g_timebase;
BenchCan g_can;
avc::SpeedTracker g_speed;

void fill_tables(int sensors, int actuators) {
    for (int i = 0; i < kTablePoints; ++i) {
        const float f = 500.0f + 4500.0f * static_cast<float>(i) / (kTablePoints - 1);
        g_freqs[i] = f;
        g_ratio_re[i] = 0.8f;
        g_ratio_im[i] = -0.3f;
        for (int s = 0; s < sensors; ++s) {
            for (int a = 0; a < actuators; ++a) {
                const float gain = 0.1f + 0.05f * static_cast<float>(s) + 0.02f * static_cast<float>(a);
                const float phase = -6.2831853f * f * static_cast<float>(2 + s % 3) / kFs;
                const int k = (i * sensors + s) * actuators + a;
                g_re[k] = gain * cosf(phase);
                g_im[k] = gain * sinf(phase);
            }
        }
    }
}

avc_config_t make_config(const Case& c) {
    avc_config_t cfg = avc::default_config();
    cfg.fs_hz = kFs;
    cfg.algorithm = c.algorithm;
    cfg.n_sensors = c.sensors;
    cfg.n_actuators = c.actuators;
    cfg.n_harmonics = c.harmonics;
    const float tones[4] = {1000.0f, 2000.0f, 2500.0f, 3000.0f};
    for (int n = 0; n < c.harmonics; ++n) cfg.fixed_hz[n] = c.harmonics == 1 ? 2500.0f : tones[n];
    cfg.weight_mode = c.algorithm == AVC_ALGO_SIMO ? AVC_WEIGHTS_PATH : AVC_WEIGHTS_EQUAL;
    cfg.update_block = c.update_block;
    if (c.algorithm == AVC_ALGO_MIXED) {
        cfg.mix_group_count = 1;
        cfg.mix_group_mask[0] = 0x78u;  // MPB1..MPB4
        cfg.mix_reference[0] = 3;
    }
    if (c.algorithm == AVC_ALGO_PROJECTED) {
        cfg.projected_measured = 6;
        cfg.projected_virtual = 0;
    }
    if (c.tracking) {
        // 10 ms blocks: the warm-up (4 blocks) ends inside the warm-up samples, and the
        // measured 4000 samples hold 20 blocks with their Kalman steps.
        cfg.path_tracking = AVC_TRACKING_ONLINE;
        cfg.tracking_block_s = 0.01f;
        cfg.tracking_memory_s = 0.2f;
    }
    if (c.can_speed) {
        // Orders 1..4 of 3rd gear's 23-tooth mesh at 3000 1/min: 1150 .. 4600 Hz.
        cfg.reference_mode = AVC_REF_RPM;
        cfg.gearbox.n_gears = 6;
        for (int g = 0; g < 6; ++g) {
            cfg.gearbox.pinion_teeth[g] = 17.0f + 3.0f * static_cast<float>(g);
            cfg.gearbox.wheel_teeth[g] = 43.0f - 3.0f * static_cast<float>(g);
        }
        cfg.gearbox.pinion_teeth[2] = 23.0f;
        cfg.gearbox.final_pinion_teeth = 17.0f;
        cfg.gearbox.final_wheel_teeth = 71.0f;
        for (int n = 0; n < c.harmonics; ++n) {
            cfg.orders[n] = static_cast<float>(n + 1);
            cfg.mesh[n] = AVC_MESH_GEAR;
        }
        cfg.initial_rpm = 3000.0f;
        cfg.initial_gear = 3;
    }
    return cfg;
}

bool configure(const Case& c) {
    fill_tables(c.sensors, c.actuators);
    const avc_table_t path{kTablePoints, g_freqs, g_re, g_im};
    const avc_table_t ratio{kTablePoints, g_freqs, g_ratio_re, g_ratio_im};
    const avc_config_t cfg = make_config(c);
    g_controller.init();
    if (g_controller.configure(cfg, &path, c.algorithm == AVC_ALGO_PROJECTED ? &ratio : nullptr, nullptr) != AVC_OK) {
        return false;
    }
    g_controller.enable();
    return true;
}

__attribute__((noinline)) void empty_step(const float* e, float* u, uint16_t* dac) {
    __asm volatile("" : : "r"(e), "r"(u), "r"(dac) : "memory");
}

__attribute__((noinline)) void empty_sample(uint32_t tick) { __asm volatile("" : : "r"(tick) : "memory"); }

void print_field(const char* name, uint64_t value, bool last = false) {
    avc::semihost::write("\"");
    avc::semihost::write(name);
    avc::semihost::write("\": ");
    avc::semihost::write_u64(value);
    avc::semihost::write(last ? "}\n" : ", ");
}

uint32_t calibrate() {
    const uint32_t iterations = 1000000u;  // subs + bne: 2 instructions per iteration
    const uint32_t t0 = systick();
    __asm volatile(
        "mov r0, %0\n"
        "1: subs r0, #1\n"
        "bne 1b\n"
        :
        : "r"(iterations)
        : "r0", "cc");
    const uint32_t ticks = ticks_between(t0, systick());
    avc::semihost::write("{\"calibration\": 1, ");
    print_field("instructions", 2ull * iterations);
    print_field("ticks", ticks, true);
    return ticks;
}

}  // namespace

int main() {
    systick_start();
    calibrate();
    g_adc_bus.fill();
    for (int k = 0; k < kBufferSamples; ++k) {
        for (int s = 0; s < AVC_MAX_SENSORS; ++s) {
            const float t = static_cast<float>(k) / kFs;
            g_inputs[k][s] = 0.05f * sinf(6.2831853f * 2500.0f * t + 0.3f * static_cast<float>(s)) +
                             0.02f * sinf(6.2831853f * 1000.0f * t);
        }
    }
    int failures = 0;
    for (const Case& c : kCases) {
        // Controller alone.
        if (!configure(c)) {
            ++failures;
            continue;
        }
        float u[AVC_MAX_ACTUATORS];
        uint16_t dac[AVC_MAX_ACTUATORS];
        for (uint32_t k = 0; k < kWarmup; ++k) g_controller.step(g_inputs[k & (kBufferSamples - 1)], u, dac);
        uint32_t t0 = systick();
        for (uint32_t k = 0; k < kSamples; ++k) g_controller.step(g_inputs[k & (kBufferSamples - 1)], u, dac);
        const uint32_t controller_ticks = ticks_between(t0, systick());
        t0 = systick();
        for (uint32_t k = 0; k < kSamples; ++k) empty_step(g_inputs[k & (kBufferSamples - 1)], u, dac);
        const uint32_t baseline_ticks = ticks_between(t0, systick());
        avc_status_t st;
        g_controller.status(&st);
        const bool controller_ok = st.state == AVC_STATE_RUNNING && st.faults == 0;

        // The full interrupt path: ADC frames in, controller, DAC words and LDAC, ring.
        configure(c);
        g_adc.init(g_adc_bus, 0, 8, avc::Ad7928Addressing::kExplicit);
        g_dac.init(g_dac_bus, 0, g_ldac, g_clock, false);
        // The interrupts run back to back here, not a period apart as on the board: the
        // wait from the queueing to the latch (2 us on the board, passed long before the
        // next tick) would be spun in the emulation and counted as the interrupt's.
        g_dac.set_queue_to_latch_ps(0);
        avc::SampleLoopConfig lc;
        lc.fs_hz = kFs;
        lc.pipelined = c.pipelined;
        g_loop.init(lc, g_adc, g_dac, g_controller, g_clock, g_queue);
        g_loop.attach_speed(nullptr);
        if (c.can_speed) {
            avc_speed_config_t sc = avc::default_board_config().speed;
            sc.source = AVC_SPEED_CAN;
            const char* field = nullptr;
            g_speed.init(sc, make_config(c).gearbox, avc::SpeedInputs{&g_timebase, nullptr, &g_can}, &field);
            g_loop.attach_speed(&g_speed);
        }
        // A run-up of 44 1/min per s over CAN at 100 Hz (one frame every 200 samples).
        auto bench = [&](uint32_t sample) {
            g_timebase.ticks += 1200u;
            if (c.can_speed && sample % 200u == 0u) {
                g_can.send(3000.0f + 44.4f * static_cast<float>(sample) / kFs, g_timebase.ticks);
            }
        };
        avc::SampleRecord record;
        uint32_t tick = 0;
        for (; tick < kWarmup; ++tick) {
            bench(tick);
            g_loop.on_sample(tick);
            g_queue.pop(record);
        }
        t0 = systick();
        uint32_t slowest = 0;  // the longest single interrupt path
        for (uint32_t k = 0; k < kSamples; ++k) {
            bench(tick);
            const uint32_t s0 = systick();
            g_loop.on_sample(tick++);
            const uint32_t one = ticks_between(s0, systick());
            if (one > slowest) slowest = one;
            if ((k & 255u) == 255u) {
                // The main loop drains the ring in the background; keep it off the clock.
                const uint32_t paused = systick();
                while (g_queue.pop(record)) {
                }
                t0 -= ticks_between(paused, systick());
            }
        }
        const uint32_t isr_ticks = ticks_between(t0, systick());
        // The same loop around an empty call: the measuring itself (clock reads, the bench's
        // speed frames), taken out of the interrupt's count like the controller's baseline.
        uint32_t ignored = 0;
        t0 = systick();
        for (uint32_t k = 0; k < kSamples; ++k) {
            bench(tick);
            const uint32_t s0 = systick();
            empty_sample(tick++);
            const uint32_t one = ticks_between(s0, systick());
            if (one > ignored) ignored = one;
            if ((k & 255u) == 255u) {
                const uint32_t paused = systick();
                t0 -= ticks_between(paused, systick());
            }
        }
        const uint32_t isr_baseline_ticks = ticks_between(t0, systick());
        // The replay peer's own share (the real LPSPI costs a register write and read per frame).
        uint16_t frames_in[8];
        const uint16_t frames_out[8] = {};
        // Called through the bus interface as the drivers call it (a volatile pointer keeps
        // the compiler from devirtualising and inlining the peer into this loop).
        avc::hal::SpiBus* volatile adc_peer = &g_adc_bus;
        avc::hal::SpiBus* volatile dac_peer = &g_dac_bus;
        t0 = systick();
        for (uint32_t k = 0; k < kSamples; ++k) {
            if (c.pipelined) {
                adc_peer->start16(0, frames_out, 8, true);
                adc_peer->finish16(frames_in);
                dac_peer->start16(0, frames_out, 2, false);
                dac_peer->finish16(nullptr);
            } else {
                adc_peer->transfer16(0, frames_out, frames_in, 8);
                dac_peer->transfer16(0, frames_out, nullptr, 2);
            }
        }
        const uint32_t peer_ticks = ticks_between(t0, systick());
        g_controller.status(&st);
        const avc::SampleLoopStatus& ls = g_loop.status();
        bool loop_ok = st.state == AVC_STATE_RUNNING && st.faults == 0 && ls.flagged_samples == 0 &&
                       ls.missed_ticks == 0 && g_queue.dropped() == 0;
        if (c.can_speed) loop_ok = loop_ok && g_speed.valid() && st.rpm > 3000.0f;  // it followed the frames
        if (!controller_ok || !loop_ok) ++failures;

        avc::semihost::write("{\"name\": \"");
        avc::semihost::write(c.name);
        avc::semihost::write("\", ");
        print_field("samples", kSamples);
        print_field("controller_ticks", controller_ticks);
        print_field("baseline_ticks", baseline_ticks);
        print_field("isr_ticks", isr_ticks);
        print_field("isr_baseline_ticks", isr_baseline_ticks);
        print_field("isr_max_baseline_ticks", ignored);
        print_field("isr_max_ticks", slowest);
        print_field("peer_ticks", peer_ticks);
        print_field("multiplications_per_sample", static_cast<uint64_t>(g_controller.multiplications_per_sample()));
        print_field("pipelined", c.pipelined ? 1u : 0u);
        print_field("state", static_cast<uint64_t>(st.state));
        print_field("faults", static_cast<uint64_t>(st.faults));
        print_field("flagged", ls.flagged_samples);
        print_field("missed", ls.missed_ticks);
        print_field("ok", controller_ok && loop_ok ? 1u : 0u, true);
    }
    return failures == 0 ? 0 : 1;
}
