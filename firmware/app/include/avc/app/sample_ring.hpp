// Lock-free single-producer single-consumer ring: the sample interrupt pushes, the main
// loop (logger, stream) pops. A full ring drops the new record and counts it, so a slow
// consumer can never stall the interrupt; the count becomes a dropout record in the log.
#pragma once

#include <stdint.h>

#include <atomic>

#include "avc/config.h"

namespace avc {

struct SampleRecord {
    uint32_t tick;                        // sample timer period count
    uint16_t adc[8];                      // raw AD7928 codes by channel
    uint16_t dac[AVC_MAX_ACTUATORS];      // MCP4922 codes written
    uint8_t bad_channels;                 // channel-ID mismatches this sample
    uint8_t controller_state;             // AVC_STATE_*
    uint8_t gear;                         // the operating point the harmonics follow
    uint8_t reserved;
    float rpm;
};

template <uint32_t Capacity>
class SampleRing {
    static_assert((Capacity & (Capacity - 1)) == 0, "capacity must be a power of two");

public:
    bool push(const SampleRecord& r) {
        const uint32_t head = head_.load(std::memory_order_relaxed);
        const uint32_t tail = tail_.load(std::memory_order_acquire);
        if (head - tail >= Capacity) {
            dropped_.store(dropped_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
            return false;
        }
        slots_[head & (Capacity - 1)] = r;
        head_.store(head + 1, std::memory_order_release);
        return true;
    }

    bool pop(SampleRecord& r) {
        const uint32_t tail = tail_.load(std::memory_order_relaxed);
        if (head_.load(std::memory_order_acquire) == tail) return false;
        r = slots_[tail & (Capacity - 1)];
        tail_.store(tail + 1, std::memory_order_release);
        return true;
    }

    uint32_t size() const { return head_.load(std::memory_order_acquire) - tail_.load(std::memory_order_acquire); }
    uint32_t dropped() const { return dropped_.load(std::memory_order_relaxed); }

private:
    SampleRecord slots_[Capacity] = {};
    std::atomic<uint32_t> head_{0};
    std::atomic<uint32_t> tail_{0};
    std::atomic<uint32_t> dropped_{0};
};

// 4096 records = 205 ms at 20 kHz, 51 ms at 80 kHz (32 bytes each, 128 KiB).
using SampleQueue = SampleRing<4096>;

}  // namespace avc
