// Native implementations of the HAL's byte link and file store over POSIX: a file
// descriptor (a pseudo-terminal for the virtual board) and a directory of real files.
// Native builds only; the board uses USB serial and the SD card (board/teensy41).
#pragma once

#include <stdint.h>

#include "avc/hal/hal.hpp"

namespace avc {
namespace native {

// Non-blocking: write() returns what the descriptor took now, read() what was there.
class FdLink final : public hal::ByteLink {
public:
    explicit FdLink(int fd = -1) : fd_(fd) {}
    void attach(int fd);
    uint32_t write(const uint8_t* data, uint32_t size) override;
    uint32_t read(uint8_t* data, uint32_t capacity) override;
    int fd() const { return fd_; }

private:
    int fd_;
};

class DirectoryFileStore final : public hal::FileStore {
public:
    static constexpr int kMaxOpen = 8;
    static constexpr int kMaxPath = 512;
    // root: an existing directory; names are plain file names inside it.
    bool init(const char* root);
    int32_t open(const char* name, bool for_writing) override;
    int32_t write(int32_t handle, const uint8_t* data, uint32_t size) override;
    int32_t read(int32_t handle, uint8_t* data, uint32_t capacity) override;
    bool seek(int32_t handle, uint32_t offset) override;
    bool preallocate(int32_t handle, uint32_t bytes) override;
    bool sync(int32_t handle) override;
    bool close(int32_t handle) override;
    bool remove(const char* name) override;
    bool exists(const char* name) override;
    bool entry(uint32_t index, char* name, uint32_t capacity, uint32_t* size) override;
    bool busy() override { return false; }
    uint32_t syncs() const { return syncs_; }

private:
    bool path_of(const char* name, char* out) const;
    char root_[kMaxPath] = {};
    int fds_[kMaxOpen] = {-1, -1, -1, -1, -1, -1, -1, -1};
    bool preallocated_[kMaxOpen] = {};
    uint32_t syncs_ = 0;
};

}  // namespace native
}  // namespace avc
