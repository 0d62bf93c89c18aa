// Teensyduino-backed implementations of the HAL: the sample timer (PIT through
// IntervalTimer, ticks counted from the DWT so a missed period shows as a gap), the USB
// serial link and the SD card file store (SdFat on the built-in SDIO slot).
// Needs Teensyduino: built by PlatformIO's teensy41 env only.
#pragma once

#include <IntervalTimer.h>
#include <SdFat.h>

#include "avc/hal/hal.hpp"
#include "lpspi_bus.hpp"
#include "pit_timing.hpp"

namespace avc {
namespace board {

class PitSampleTimer final : public hal::SampleTimer {
public:
    PitSampleTimer(DwtClock& clock, uint8_t priority) : clock_(&clock), priority_(priority) {}
    // False for a rate the 24 MHz PIT cannot make exactly (pit_timing.hpp).
    bool start(uint32_t rate_hz, hal::SampleHandler handler, void* context) override;
    void stop() override;

private:
    static void trampoline();
    void fire();
    static PitSampleTimer* active_;
    IntervalTimer timer_;
    DwtClock* clock_;
    uint8_t priority_;
    hal::SampleHandler handler_ = nullptr;
    void* context_ = nullptr;
    TickCounter ticks_;
};

// Never blocks: writes what the USB buffer takes now and reports how much that was.
class UsbSerialLink final : public hal::ByteLink {
public:
    uint32_t write(const uint8_t* data, uint32_t size) override;
    uint32_t read(uint8_t* data, uint32_t capacity) override;
};

class SdFileStore final : public hal::FileStore {
public:
    static constexpr int kMaxOpen = 4;
    bool begin();  // SDIO, FIFO mode
    int32_t open(const char* name, bool for_writing) override;
    int32_t write(int32_t handle, const uint8_t* data, uint32_t size) override;
    int32_t read(int32_t handle, uint8_t* data, uint32_t capacity) override;
    bool seek(int32_t handle, uint32_t offset) override;
    // Contiguous clusters reserved up front (SdFat preAllocate); close() truncates.
    bool preallocate(int32_t handle, uint32_t bytes) override;
    // SdFat sync(): the directory entry gets the length written so far (exFAT's valid
    // length, FAT32's size), so a power cut keeps everything up to here.
    bool sync(int32_t handle) override;
    bool close(int32_t handle) override;
    bool remove(const char* name) override;
    bool exists(const char* name) override;
    bool entry(uint32_t index, char* name, uint32_t capacity, uint32_t* size) override;
    // The card is still programming (SdFat's busy check): the logger waits, not the loop.
    bool busy() override;

private:
    FsFile* file(int32_t handle);
    SdFs sd_;
    FsFile files_[kMaxOpen];
    bool preallocated_[kMaxOpen] = {};
    bool ready_ = false;
};

}  // namespace board
}  // namespace avc
