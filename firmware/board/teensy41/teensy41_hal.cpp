#include "teensy41_hal.hpp"

#include <Arduino.h>

#include "board_config.h"

namespace avc {
namespace board {

PitSampleTimer* PitSampleTimer::active_ = nullptr;

bool PitSampleTimer::start(uint32_t rate_hz, hal::SampleHandler handler, void* context) {
    const PitSchedule schedule = pit_schedule(kPitClockHz, F_CPU_ACTUAL, rate_hz);
    if (!schedule.ok || handler == nullptr) return false;
    handler_ = handler;
    context_ = context;
    active_ = this;
    timer_.priority(priority_);
    ticks_.start(schedule, clock_->cycles());
    // IntervalTimer programs LDVAL = 24 x us - 0.5, truncated: this period gives exactly
    // counts - 1 (the fraction .5 sits far from float rounding at these magnitudes).
    const float period_us = static_cast<float>(schedule.counts) / static_cast<float>(kPitClockHz / 1000000u);
    return timer_.begin(trampoline, period_us);
}

void PitSampleTimer::stop() {
    timer_.end();
    active_ = nullptr;
}

void PitSampleTimer::trampoline() {
    if (active_ != nullptr) active_->fire();
}

void PitSampleTimer::fire() { handler_(context_, ticks_.on_interrupt(clock_->cycles())); }

uint32_t UsbSerialLink::write(const uint8_t* data, uint32_t size) {
    const int room = Serial.availableForWrite();
    const uint32_t n = room > 0 ? (static_cast<uint32_t>(room) < size ? static_cast<uint32_t>(room) : size) : 0u;
    return n > 0 ? static_cast<uint32_t>(Serial.write(data, n)) : 0u;
}

uint32_t UsbSerialLink::read(uint8_t* data, uint32_t capacity) {
    const int available = Serial.available();
    if (available <= 0) return 0;
    const uint32_t n = static_cast<uint32_t>(available) < capacity ? static_cast<uint32_t>(available) : capacity;
    return static_cast<uint32_t>(Serial.readBytes(reinterpret_cast<char*>(data), n));
}

bool SdFileStore::begin() {
    ready_ = sd_.begin(SdioConfig(FIFO_SDIO));
    return ready_;
}

FsFile* SdFileStore::file(int32_t handle) {
    if (!ready_ || handle < 0 || handle >= kMaxOpen || !files_[handle].isOpen()) return nullptr;
    return &files_[handle];
}

int32_t SdFileStore::open(const char* name, bool for_writing) {
    if (!ready_) return -1;
    for (int32_t h = 0; h < kMaxOpen; ++h) {
        if (files_[h].isOpen()) continue;
        const oflag_t flags = for_writing ? (O_RDWR | O_CREAT | O_TRUNC) : O_RDONLY;
        return files_[h].open(name, flags) ? h : -1;
    }
    return -1;
}

int32_t SdFileStore::write(int32_t handle, const uint8_t* data, uint32_t size) {
    FsFile* f = file(handle);
    return f != nullptr ? static_cast<int32_t>(f->write(data, size)) : -1;
}

int32_t SdFileStore::read(int32_t handle, uint8_t* data, uint32_t capacity) {
    FsFile* f = file(handle);
    return f != nullptr ? static_cast<int32_t>(f->read(data, capacity)) : -1;
}

bool SdFileStore::seek(int32_t handle, uint32_t offset) {
    FsFile* f = file(handle);
    return f != nullptr && f->seekSet(offset);
}

bool SdFileStore::preallocate(int32_t handle, uint32_t bytes) {
    FsFile* f = file(handle);
    if (f == nullptr || !f->preAllocate(bytes)) return false;
    preallocated_[handle] = true;
    return true;
}

bool SdFileStore::sync(int32_t handle) {
    FsFile* f = file(handle);
    return f != nullptr && f->sync();
}

bool SdFileStore::close(int32_t handle) {
    FsFile* f = file(handle);
    if (f == nullptr) return false;
    // Give back the preallocated clusters past the last byte written.
    const bool trimmed = !preallocated_[handle] || f->truncate();
    preallocated_[handle] = false;
    return f->close() && trimmed;
}

bool SdFileStore::remove(const char* name) { return ready_ && sd_.remove(name); }

bool SdFileStore::exists(const char* name) { return ready_ && sd_.exists(name); }

bool SdFileStore::entry(uint32_t index, char* name, uint32_t capacity, uint32_t* size) {
    if (!ready_) return false;
    FsFile root;
    if (!root.open("/")) return false;
    FsFile f;
    uint32_t seen = 0;
    bool found = false;
    while (f.openNext(&root, O_RDONLY)) {
        if (!f.isDir() && seen++ == index) {
            found = f.getName(name, capacity) > 0;
            if (size != nullptr) *size = static_cast<uint32_t>(f.fileSize());
            f.close();
            break;
        }
        f.close();
    }
    root.close();
    return found;
}

bool SdFileStore::busy() { return !ready_ || sd_.card()->isBusy(); }

}  // namespace board
}  // namespace avc
