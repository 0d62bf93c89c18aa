// Hardware abstraction the application sees. One implementation per target: the Teensy
// 4.1 board layer (firmware/board/teensy41) and the native one (firmware/native), whose
// buses are served by virtual chips. Interfaces only: no heap, no RTTI, and no virtual
// destructors (objects are never deleted through these types).
#pragma once

#include <stdint.h>

namespace avc {
namespace hal {

// A bus of 16-bit SPI frames, MSB first. Each frame is one chip-select assertion
// (CS low, 16 clocks, CS high): the AD7928 converts once per frame and the MCP4922
// takes one command word per frame. in may be null for write-only devices.
// transfer16 returns once the last frame's chip select has risen, so a caller may time
// what follows (the MCP4922's LDAC) from that edge. It never waits without bound: false
// means a frame did not complete within its time budget (a stalled bus); the bus is then
// reset and in[] holds no data.
//
// The same frames in two halves, so the caller computes while they are on the wire:
// start16 queues at most kMaxQueuedFrames frames (the LPSPI's 16-entry FIFOs, one entry
// for the command) and returns at once; finish16 waits (bounded, as transfer16) until the
// last chip select has risen and reads their words into in (null: discarded). One transfer
// is in flight per bus; transfer16 must not be called between the two halves.
class SpiBus {
public:
    static constexpr uint32_t kMaxQueuedFrames = 15;
    virtual bool transfer16(uint8_t chip_select, const uint16_t* out, uint16_t* in, uint32_t frames) = 0;
    virtual bool start16(uint8_t chip_select, const uint16_t* out, uint32_t frames, bool read) = 0;
    virtual bool finish16(uint16_t* in) = 0;

protected:
    ~SpiBus() = default;
};

class DigitalOut {
public:
    virtual void write(bool high) = 0;

protected:
    ~DigitalOut() = default;
};

// A free-running cycle counter (the board's DWT CYCCNT at F_CPU_ACTUAL) and the short
// busy-waits that chip timing needs (tens to hundreds of nanoseconds; never longer).
class Clock {
public:
    virtual uint32_t cycles() = 0;
    virtual uint32_t cycles_per_second() const = 0;
    // At least ns nanoseconds pass before this returns (the native clock advances its
    // virtual time instead of spinning).
    virtual void delay_ns(uint32_t ns) = 0;

protected:
    ~Clock() = default;
};

// Periodic sample interrupt. The handler receives the timer's own period count, so a
// late or missed interrupt shows up as a gap in the ticks.
using SampleHandler = void (*)(void* context, uint32_t tick);

class SampleTimer {
public:
    virtual bool start(uint32_t rate_hz, SampleHandler handler, void* context) = 0;
    virtual void stop() = 0;

protected:
    ~SampleTimer() = default;
};

// A free-running 32-bit counter that edges and CAN frames are stamped in (the board's GPT2
// at 24 MHz; natively, virtual time). The sample interrupt reads it to know "now".
class Timebase {
public:
    virtual uint32_t now() = 0;
    virtual uint32_t hz() const = 0;

protected:
    ~Timebase() = default;
};

// Input-capture edges of a tachometer: the hardware latches the timebase at each edge; an
// interrupt queues the stamps. pop() is non-blocking; dropped() counts queue overflows.
class EdgeCapture {
public:
    virtual bool start() = 0;
    virtual bool pop(uint32_t* ticks) = 0;
    virtual uint32_t dropped() = 0;

protected:
    ~EdgeCapture() = default;
};

// A received classic CAN 2.0 frame, stamped with the timebase on reception.
struct CanFrame {
    uint32_t id;        // 11 or 29 bits
    uint32_t ticks;     // timebase at reception
    uint8_t extended;   // 1: 29-bit identifier
    uint8_t dlc;        // 0..8
    uint8_t reserved[2];
    uint8_t data[8];
};

// A CAN controller receiving every frame on the bus (the board's FlexCAN1, natively a
// queue the simulator fills). pop() is non-blocking.
class CanBus {
public:
    virtual bool start(uint32_t bitrate) = 0;
    virtual bool pop(CanFrame* frame) = 0;
    virtual uint32_t dropped() = 0;   // frames the receive queue could not hold
    virtual uint32_t errors() = 0;    // bus errors the controller counted

protected:
    ~CanBus() = default;
};

// Byte stream to the host (USB serial on the board, a pseudo-terminal natively).
class ByteLink {
public:
    virtual uint32_t write(const uint8_t* data, uint32_t size) = 0;
    virtual uint32_t read(uint8_t* data, uint32_t capacity) = 0;

protected:
    ~ByteLink() = default;
};

// Flat file store (SD card on the board, a directory natively). One writer at a time
// is enough for the logger; readers may be open beside it.
class FileStore {
public:
    virtual int32_t open(const char* name, bool for_writing) = 0;  // handle >= 0, or < 0
    virtual int32_t write(int32_t handle, const uint8_t* data, uint32_t size) = 0;
    virtual int32_t read(int32_t handle, uint8_t* data, uint32_t capacity) = 0;
    virtual bool seek(int32_t handle, uint32_t offset) = 0;
    // Reserve contiguous space for a file being written, so that later writes never wait
    // for cluster allocation; close() gives back what was not written.
    virtual bool preallocate(int32_t handle, uint32_t bytes) = 0;
    // Commit what was written so far to the medium, with the file's length: after a
    // power cut the file holds at least this much (exFAT records the valid length only
    // here and at close).
    virtual bool sync(int32_t handle) = 0;
    virtual bool close(int32_t handle) = 0;
    virtual bool remove(const char* name) = 0;
    // Whether a file of this name exists (whatever handles are in use).
    virtual bool exists(const char* name) = 0;
    // The index-th file (0-based, any stable order): its name and size; false past the end.
    virtual bool entry(uint32_t index, char* name, uint32_t capacity, uint32_t* size) = 0;
    // True while the medium is still programming a previous write (SD busy): the logger
    // then keeps its data buffered instead of stalling the main loop.
    virtual bool busy() = 0;

protected:
    ~FileStore() = default;
};

}  // namespace hal
}  // namespace avc
