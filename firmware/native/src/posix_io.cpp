#include "avc/native/posix_io.hpp"

#include <errno.h>
#include <fcntl.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

namespace avc {
namespace native {

void FdLink::attach(int fd) {
    fd_ = fd;
    if (fd_ >= 0) fcntl(fd_, F_SETFL, fcntl(fd_, F_GETFL) | O_NONBLOCK);
}

uint32_t FdLink::write(const uint8_t* data, uint32_t size) {
    if (fd_ < 0 || size == 0) return 0;
    const ssize_t n = ::write(fd_, data, size);
    return n > 0 ? static_cast<uint32_t>(n) : 0u;  // EAGAIN: the host is not reading; drop, do not wait
}

uint32_t FdLink::read(uint8_t* data, uint32_t capacity) {
    if (fd_ < 0 || capacity == 0) return 0;
    const ssize_t n = ::read(fd_, data, capacity);
    return n > 0 ? static_cast<uint32_t>(n) : 0u;
}

bool DirectoryFileStore::init(const char* root) {
    struct stat st {};
    if (root == nullptr || strlen(root) + 2 > sizeof(root_) || stat(root, &st) != 0 || !S_ISDIR(st.st_mode)) {
        return false;
    }
    strcpy(root_, root);
    return true;
}

bool DirectoryFileStore::path_of(const char* name, char* out) const {
    // Plain names only: no directories, no way out of the root.
    if (name == nullptr || name[0] == '\0' || strchr(name, '/') != nullptr || strcmp(name, "..") == 0) return false;
    if (strlen(root_) + 1 + strlen(name) + 1 > static_cast<size_t>(kMaxPath)) return false;
    strcpy(out, root_);
    strcat(out, "/");
    strcat(out, name);
    return true;
}

int32_t DirectoryFileStore::open(const char* name, bool for_writing) {
    char path[kMaxPath];
    if (root_[0] == '\0' || !path_of(name, path)) return -1;
    for (int32_t h = 0; h < kMaxOpen; ++h) {
        if (fds_[h] >= 0) continue;
        const int fd = for_writing ? ::open(path, O_RDWR | O_CREAT | O_TRUNC, 0644) : ::open(path, O_RDONLY);
        if (fd < 0) return -1;
        fds_[h] = fd;
        return h;
    }
    return -1;
}

int32_t DirectoryFileStore::write(int32_t handle, const uint8_t* data, uint32_t size) {
    if (handle < 0 || handle >= kMaxOpen || fds_[handle] < 0) return -1;
    uint32_t done = 0;
    while (done < size) {
        const ssize_t n = ::write(fds_[handle], data + done, size - done);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) return done > 0 ? static_cast<int32_t>(done) : -1;
        done += static_cast<uint32_t>(n);
    }
    return static_cast<int32_t>(done);
}

int32_t DirectoryFileStore::read(int32_t handle, uint8_t* data, uint32_t capacity) {
    if (handle < 0 || handle >= kMaxOpen || fds_[handle] < 0) return -1;
    const ssize_t n = ::read(fds_[handle], data, capacity);
    return n >= 0 ? static_cast<int32_t>(n) : -1;
}

bool DirectoryFileStore::close(int32_t handle) {
    if (handle < 0 || handle >= kMaxOpen || fds_[handle] < 0) return false;
    const bool ok = ::close(fds_[handle]) == 0;
    fds_[handle] = -1;
    return ok;
}

bool DirectoryFileStore::remove(const char* name) {
    char path[kMaxPath];
    return root_[0] != '\0' && path_of(name, path) && ::unlink(path) == 0;
}

}  // namespace native
}  // namespace avc
