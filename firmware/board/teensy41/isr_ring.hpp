// What a hardware interrupt hands the sample interrupt: a lock-free single-producer,
// single-consumer ring (the capture or CAN interrupt pushes, the sample interrupt pops,
// and may preempt the pusher). A full ring drops the new entry and counts it.
#pragma once

#include <stdint.h>

#include <atomic>

namespace avc {
namespace board {

template <typename Item, uint32_t Capacity>
class IsrRing {
    static_assert((Capacity & (Capacity - 1)) == 0, "capacity must be a power of two");

public:
    bool push(const Item& x) {
        const uint32_t head = head_.load(std::memory_order_relaxed);
        if (head - tail_.load(std::memory_order_acquire) >= Capacity) {
            dropped_.store(dropped_.load(std::memory_order_relaxed) + 1u, std::memory_order_relaxed);
            return false;
        }
        items_[head & (Capacity - 1)] = x;
        head_.store(head + 1u, std::memory_order_release);
        return true;
    }
    bool pop(Item* x) {
        const uint32_t tail = tail_.load(std::memory_order_relaxed);
        if (head_.load(std::memory_order_acquire) == tail) return false;
        *x = items_[tail & (Capacity - 1)];
        tail_.store(tail + 1u, std::memory_order_release);
        return true;
    }
    uint32_t dropped() const { return dropped_.load(std::memory_order_relaxed); }
    // Only while the producer is stopped.
    void reset() {
        head_.store(0, std::memory_order_relaxed);
        tail_.store(0, std::memory_order_relaxed);
    }

private:
    Item items_[Capacity] = {};
    std::atomic<uint32_t> head_{0};
    std::atomic<uint32_t> tail_{0};
    std::atomic<uint32_t> dropped_{0};
};

}  // namespace board
}  // namespace avc
