#include "avc/native/posix_io.hpp"

#include <errno.h>
#include <dirent.h>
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
        preallocated_[h] = false;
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

bool DirectoryFileStore::seek(int32_t handle, uint32_t offset) {
    if (handle < 0 || handle >= kMaxOpen || fds_[handle] < 0) return false;
    return ::lseek(fds_[handle], static_cast<off_t>(offset), SEEK_SET) == static_cast<off_t>(offset);
}

bool DirectoryFileStore::preallocate(int32_t handle, uint32_t bytes) {
    if (handle < 0 || handle >= kMaxOpen || fds_[handle] < 0) return false;
    // As on the card: the file is that long (zero-filled) until close() trims it, so a
    // process killed mid-log leaves a tail of zeros for the reader to pass over.
    if (posix_fallocate(fds_[handle], 0, static_cast<off_t>(bytes)) != 0) return false;
    preallocated_[handle] = true;
    return true;
}

bool DirectoryFileStore::sync(int32_t handle) {
    if (handle < 0 || handle >= kMaxOpen || fds_[handle] < 0) return false;
    ++syncs_;
    return fsync(fds_[handle]) == 0;
}

bool DirectoryFileStore::close(int32_t handle) {
    if (handle < 0 || handle >= kMaxOpen || fds_[handle] < 0) return false;
    bool trimmed = true;
    if (preallocated_[handle]) {
        const off_t end = ::lseek(fds_[handle], 0, SEEK_CUR);
        trimmed = end >= 0 && ::ftruncate(fds_[handle], end) == 0;
        preallocated_[handle] = false;
    }
    const bool ok = ::close(fds_[handle]) == 0 && trimmed;
    fds_[handle] = -1;
    return ok;
}

bool DirectoryFileStore::remove(const char* name) {
    char path[kMaxPath];
    return root_[0] != '\0' && path_of(name, path) && ::unlink(path) == 0;
}

bool DirectoryFileStore::exists(const char* name) {
    char path[kMaxPath];
    struct stat st;
    return root_[0] != '\0' && path_of(name, path) && ::stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

bool DirectoryFileStore::entry(uint32_t index, char* name, uint32_t capacity, uint32_t* size) {
    if (root_[0] == '\0' || name == nullptr || capacity == 0) return false;
    DIR* dir = ::opendir(root_);
    if (dir == nullptr) return false;
    uint32_t seen = 0;
    bool found = false;
    // Regular files in name order would need a sort buffer; readdir order is stable for
    // an unchanged directory, which is all a listing needs.
    while (struct dirent* e = ::readdir(dir)) {
        char path[kMaxPath];
        struct stat st {};
        if (!path_of(e->d_name, path) || stat(path, &st) != 0 || !S_ISREG(st.st_mode)) continue;
        if (strlen(e->d_name) + 1 > capacity) continue;
        if (seen++ != index) continue;
        strcpy(name, e->d_name);
        if (size != nullptr) *size = static_cast<uint32_t>(st.st_size);
        found = true;
        break;
    }
    ::closedir(dir);
    return found;
}

}  // namespace native
}  // namespace avc
