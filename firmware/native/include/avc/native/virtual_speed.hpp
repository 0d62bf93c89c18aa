// The speed inputs of a native board: a 24 MHz timebase in virtual time (the board's
// GPT2), a tachometer capture and a CAN controller. The simulator schedules edges and
// frames at their times; each is delivered into the same small queue the board's capture
// and receive interrupts fill, when virtual time passes it, stamped with the timebase as
// the hardware would stamp it. A full queue drops and counts, as on the board.
#pragma once

#include <stdint.h>
#include <string.h>

#include "avc/hal/hal.hpp"
#include "avc/native/virtual_chips.hpp"

namespace avc {
namespace native {

class VirtualTimebase final : public hal::Timebase {
public:
    static constexpr uint32_t kHz = 24000000u;
    explicit VirtualTimebase(VirtualTime& time) : time_(&time) {}
    uint32_t now() override { return ticks_at(time_->now_ps()); }
    uint32_t hz() const override { return kHz; }
    // 24 MHz: one tick is 125000 / 3 ps; the counter wraps every 179 s.
    static uint32_t ticks_at(uint64_t ps) { return static_cast<uint32_t>(ps * 3u / 125000u); }

private:
    VirtualTime* time_;
};

// Events waiting for their time, in time order (the caller schedules them so).
template <typename Event, uint32_t Capacity>
class Schedule {
    static_assert((Capacity & (Capacity - 1)) == 0, "capacity must be a power of two");

public:
    bool push(const Event& e) {
        if (head_ - tail_ >= Capacity) return false;
        slots_[head_++ & (Capacity - 1)] = e;
        return true;
    }
    const Event* due(uint64_t now_ps) const {
        if (head_ == tail_) return nullptr;
        const Event& e = slots_[tail_ & (Capacity - 1)];
        return e.at_ps <= now_ps ? &e : nullptr;
    }
    void drop_front() { ++tail_; }
    uint32_t size() const { return head_ - tail_; }
    void clear() { head_ = tail_ = 0; }

private:
    Event slots_[Capacity] = {};
    uint32_t head_ = 0;
    uint32_t tail_ = 0;
};

// What the board's interrupt hands the main code: a small ring, dropping when full.
template <typename Item, uint32_t Capacity>
class DeliveryQueue {
public:
    bool push(const Item& x) {
        if (count_ >= Capacity) {
            ++dropped_;
            return false;
        }
        items_[(first_ + count_++) % Capacity] = x;
        return true;
    }
    bool pop(Item* x) {
        if (count_ == 0) return false;
        *x = items_[first_];
        first_ = (first_ + 1u) % Capacity;
        --count_;
        return true;
    }
    uint32_t dropped() const { return dropped_; }
    void reset() { first_ = count_ = dropped_ = 0; }

private:
    Item items_[Capacity] = {};
    uint32_t first_ = 0;
    uint32_t count_ = 0;
    uint32_t dropped_ = 0;
};

// The board's capture and receive rings hold 64 entries each (teensy41_hal.hpp).
constexpr uint32_t kSpeedQueueEntries = 64;
constexpr uint32_t kSpeedScheduleEntries = 8192;

class VirtualEdgeCapture final : public hal::EdgeCapture {
public:
    struct Edge {
        uint64_t at_ps;
    };
    bool start() override {
        started_ = true;
        queue_.reset();
        return true;
    }
    bool pop(uint32_t* ticks) override { return queue_.pop(ticks); }
    uint32_t dropped() override { return queue_.dropped(); }
    // An edge at a virtual time; false when the schedule is full (the caller schedules less ahead).
    bool schedule(uint64_t at_ps) { return schedule_.push(Edge{at_ps}); }
    // The capture interrupt for every edge up to now: latched at its own time.
    void deliver(uint64_t now_ps) {
        while (const Edge* e = schedule_.due(now_ps)) {
            if (started_) queue_.push(VirtualTimebase::ticks_at(e->at_ps));
            schedule_.drop_front();
        }
    }
    uint32_t pending() const { return schedule_.size(); }

private:
    bool started_ = false;
    Schedule<Edge, kSpeedScheduleEntries> schedule_;
    DeliveryQueue<uint32_t, kSpeedQueueEntries> queue_;
};

class VirtualCanBus final : public hal::CanBus {
public:
    struct Arrival {
        uint64_t at_ps;  // the end of the frame on the wire: when the controller has it
        hal::CanFrame frame;
    };
    bool start(uint32_t bitrate) override {
        bitrate_ = bitrate;
        queue_.reset();
        return bitrate == 125000u || bitrate == 250000u || bitrate == 500000u || bitrate == 1000000u;
    }
    bool pop(hal::CanFrame* frame) override { return queue_.pop(frame); }
    uint32_t dropped() override { return queue_.dropped(); }
    uint32_t errors() override { return errors_; }
    // The bench's bitrate (the frames the simulator schedules run at it).
    void set_bus_bitrate(uint32_t bitrate) { bus_bitrate_ = bitrate; }
    bool schedule(uint64_t at_ps, const hal::CanFrame& f) { return schedule_.push(Arrival{at_ps, f}); }
    // The receive interrupt for every frame that has arrived: stamped on reception. A
    // controller started at another bitrate than the bus's receives nothing and counts
    // an error per frame, as a real one sees error frames.
    void deliver(uint64_t now_ps) {
        while (const Arrival* a = schedule_.due(now_ps)) {
            if (bitrate_ != 0 && bitrate_ != bus_bitrate_) {
                ++errors_;
            } else if (bitrate_ != 0) {
                hal::CanFrame f = a->frame;
                f.ticks = VirtualTimebase::ticks_at(a->at_ps);
                queue_.push(f);
            }
            schedule_.drop_front();
        }
    }
    uint32_t pending() const { return schedule_.size(); }

private:
    uint32_t bitrate_ = 0;
    uint32_t bus_bitrate_ = 500000u;
    uint32_t errors_ = 0;
    Schedule<Arrival, kSpeedScheduleEntries> schedule_;
    DeliveryQueue<hal::CanFrame, kSpeedQueueEntries> queue_;
};

}  // namespace native
}  // namespace avc
