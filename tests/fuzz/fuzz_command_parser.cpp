// libFuzzer target: the device's command parser. The input is cut into requests
// (command, length, payload), each wrapped in a valid frame (so the parser, not the CRC,
// sees the bytes), sent to a Device on virtual chips with an in-memory card, with samples
// and main-loop passes in between. Raw bytes are mixed in too. Nothing may crash, hang or
// touch memory out of bounds, whatever the requests say.
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <new>

#include "avc/app/device.hpp"
#include "avc/app/frame_codec.hpp"
#include "avc/native/virtual_board.hpp"

namespace {

class MemoryLink final : public avc::hal::ByteLink {
public:
    uint32_t write(const uint8_t*, uint32_t size) override { return size; }  // the host reads everything
    uint32_t read(uint8_t* data, uint32_t capacity) override {
        const uint32_t n = size_ - at_ < capacity ? size_ - at_ : capacity;
        memcpy(data, buffer_ + at_, n);
        at_ += n;
        return n;
    }
    void load(const uint8_t* data, uint32_t size) {
        memcpy(buffer_, data, size);
        size_ = size;
        at_ = 0;
    }

private:
    uint8_t buffer_[AVC_LINK_MAX_ENCODED * 2];
    uint32_t size_ = 0;
    uint32_t at_ = 0;
};

// A card with a few small files, held in memory.
class MemoryStore final : public avc::hal::FileStore {
public:
    static constexpr int kFiles = 4;
    static constexpr uint32_t kSize = 1u << 16;
    int32_t open(const char* name, bool for_writing) override {
        int slot = find(name);
        if (slot < 0 && for_writing) slot = free_slot();
        if (slot < 0 || strlen(name) >= sizeof(names_[0])) return -1;
        strcpy(names_[slot], name);
        if (for_writing) sizes_[slot] = 0;
        pos_[slot] = 0;
        return slot;
    }
    int32_t write(int32_t h, const uint8_t* data, uint32_t size) override {
        if (!valid(h)) return -1;
        const uint32_t n = pos_[h] + size <= kSize ? size : kSize - pos_[h];
        memcpy(files_[h] + pos_[h], data, n);
        pos_[h] += n;
        if (pos_[h] > sizes_[h]) sizes_[h] = pos_[h];
        return static_cast<int32_t>(n);
    }
    int32_t read(int32_t h, uint8_t* data, uint32_t capacity) override {
        if (!valid(h)) return -1;
        const uint32_t n = sizes_[h] - pos_[h] < capacity ? sizes_[h] - pos_[h] : capacity;
        memcpy(data, files_[h] + pos_[h], n);
        pos_[h] += n;
        return static_cast<int32_t>(n);
    }
    bool seek(int32_t h, uint32_t offset) override {
        if (!valid(h) || offset > sizes_[h]) return false;
        pos_[h] = offset;
        return true;
    }
    bool preallocate(int32_t h, uint32_t) override { return valid(h); }
    bool sync(int32_t h) override { return valid(h); }
    bool close(int32_t h) override { return valid(h); }
    bool exists(const char* name) override { return find(name) >= 0; }
    bool remove(const char* name) override {
        const int slot = find(name);
        if (slot < 0) return false;
        names_[slot][0] = '\0';
        return true;
    }
    bool entry(uint32_t index, char* name, uint32_t capacity, uint32_t* size) override {
        uint32_t seen = 0;
        for (int i = 0; i < kFiles; ++i) {
            if (names_[i][0] == '\0' || seen++ != index) continue;
            if (strlen(names_[i]) + 1 > capacity) return false;
            strcpy(name, names_[i]);
            *size = sizes_[i];
            return true;
        }
        return false;
    }
    bool busy() override { return false; }

private:
    bool valid(int32_t h) const { return h >= 0 && h < kFiles && names_[h][0] != '\0'; }
    int find(const char* name) const {
        for (int i = 0; i < kFiles; ++i) {
            if (names_[i][0] != '\0' && strcmp(names_[i], name) == 0) return i;
        }
        return -1;
    }
    int free_slot() const {
        for (int i = 0; i < kFiles; ++i) {
            if (names_[i][0] == '\0') return i;
        }
        return -1;
    }
    char names_[kFiles][40] = {};
    uint8_t files_[kFiles][kSize];
    uint32_t sizes_[kFiles] = {};
    uint32_t pos_[kFiles] = {};
};

class NoBoard final : public avc::BoardControl {
public:
    void stop_sampling() override {}
    bool start_sampling(float) override { return true; }
    uint32_t uptime_ms() override { return 0; }
    uint32_t random32() override { return 0x12345678u; }
};

struct Rig {
    avc::native::VirtualBoard board;
    avc::Identifier identifier;
    avc::Device device;
    MemoryLink link;
    MemoryStore store;
    NoBoard control;
    avc::PathTable secondary;
    avc::ScalarTable transmissibility;
    uint8_t log_buffer[1u << 14];
    uint8_t tx_buffer[1u << 14];
    uint32_t tick = 0;

    void init() {
        board.wire();
        const avc_board_config_t cfg = avc::default_board_config();
        board.loop.init(avc::sample_loop_config(cfg), board.adc, board.dac, board.controller, board.clock, board.queue);
        const avc::DeviceParts parts{&board.loop, &board.controller, &board.queue, &identifier,
                                     &board.adc,  &link,             &store,       &control,
                                     &board.speed, board.speed_inputs()};
        const avc::DeviceBuffers buffers{&secondary, &transmissibility, log_buffer, sizeof(log_buffer),
                                         tx_buffer,  sizeof(tx_buffer)};
        if (!device.init(parts, buffers, avc::DeviceIdentity{"fuzz", "fuzz", "fuzz", 0}, cfg)) __builtin_trap();
    }
    void run(int samples) {
        for (int i = 0; i < samples; ++i) board.sample(tick++);
        device.poll();
    }
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    static Rig* rig = new (static_cast<void*>(new uint8_t[sizeof(Rig)])) Rig();
    // A fresh device per input, so inputs do not depend on one another.
    rig->~Rig();
    new (static_cast<void*>(rig)) Rig();
    rig->init();
    uint16_t seq = 1;
    size_t at = 0;
    while (at + 3 <= size) {
        const uint8_t command = data[at];
        const uint16_t length = static_cast<uint16_t>(data[at + 1] | (data[at + 2] << 8)) % (AVC_LINK_MAX_PAYLOAD + 1);
        at += 3;
        const size_t n = length < size - at ? length : size - at;
        uint8_t frame[AVC_LINK_MAX_ENCODED];
        size_t bytes;
        if (command == 0xFF) {
            // Raw bytes, not a frame: the decoder must cope.
            bytes = n < sizeof(frame) ? n : sizeof(frame);
            memcpy(frame, data + at, bytes);
        } else {
            const uint8_t kind = (command & 0x80) ? static_cast<uint8_t>(command & 7) : AVC_KIND_REQUEST;
            avc_frame_header_t h{AVC_PROTOCOL_VERSION, kind, seq, 0, static_cast<uint8_t>(command & 0x7F), 0, 0};
            // Repeat a sequence number now and then: the retransmission path.
            if ((command & 0x40) == 0) ++seq;
            bytes = avc::encode_frame(h, data + at, n, frame);
        }
        at += n;
        rig->link.load(frame, static_cast<uint32_t>(bytes));
        rig->run(1 + (command & 15));
    }
    rig->run(64);  // let pending changes, logs and identification proceed
    return 0;
}
