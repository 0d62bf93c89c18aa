// The native byte link and file store on real descriptors and real files.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <cstring>

#include <cstdio>
#include <string>
#include <vector>

#include "avc/native/posix_io.hpp"

namespace {

std::string temp_dir() {
    char pattern[] = "/tmp/avc-store-XXXXXX";
    const char* dir = mkdtemp(pattern);
    return dir ? dir : "";
}

TEST(DirectoryFileStore, WritesReadsAndRemovesRealFiles) {
    const std::string root = temp_dir();
    ASSERT_FALSE(root.empty());
    avc::native::DirectoryFileStore store;
    ASSERT_TRUE(store.init(root.c_str()));
    std::vector<uint8_t> data(100000);
    for (size_t i = 0; i < data.size(); ++i) data[i] = static_cast<uint8_t>(i * 31u + 7u);
    const int32_t h = store.open("log0001.avc", true);
    ASSERT_GE(h, 0);
    EXPECT_EQ(store.write(h, data.data(), static_cast<uint32_t>(data.size())), static_cast<int32_t>(data.size()));
    EXPECT_TRUE(store.close(h));
    // The file is really there, with the bytes written.
    FILE* f = std::fopen((root + "/log0001.avc").c_str(), "rb");
    ASSERT_NE(f, nullptr);
    std::vector<uint8_t> back(data.size() + 10);
    EXPECT_EQ(std::fread(back.data(), 1, back.size(), f), data.size());
    std::fclose(f);
    back.resize(data.size());
    EXPECT_EQ(back, data);
    const int32_t r = store.open("log0001.avc", false);
    ASSERT_GE(r, 0);
    uint8_t head[4];
    EXPECT_EQ(store.read(r, head, 4), 4);
    EXPECT_EQ(head[1], data[1]);
    EXPECT_TRUE(store.close(r));
    EXPECT_TRUE(store.remove("log0001.avc"));
    EXPECT_FALSE(store.remove("log0001.avc"));
    rmdir(root.c_str());
}

TEST(DirectoryFileStore, RefusesNamesOutsideItsRoot) {
    const std::string root = temp_dir();
    avc::native::DirectoryFileStore store;
    ASSERT_TRUE(store.init(root.c_str()));
    EXPECT_LT(store.open("../escape", true), 0);
    EXPECT_LT(store.open("", true), 0);
    EXPECT_LT(store.open("missing.avc", false), 0);
    EXPECT_FALSE(store.init("/nonexistent/avc"));
    rmdir(root.c_str());
}

TEST(FdLink, CarriesBytesOverAPseudoTerminalWithoutBlocking) {
    const int master = posix_openpt(O_RDWR | O_NOCTTY);
    ASSERT_GE(master, 0);
    ASSERT_EQ(grantpt(master), 0);
    ASSERT_EQ(unlockpt(master), 0);
    const int slave = ::open(ptsname(master), O_RDWR | O_NOCTTY);
    ASSERT_GE(slave, 0);
    // Raw mode on the device side so bytes pass unchanged.
    avc::native::FdLink device(-1), host(-1);
    device.attach(slave);
    host.attach(master);
    termios tio{};
    tcgetattr(slave, &tio);
    cfmakeraw(&tio);
    tcsetattr(slave, TCSANOW, &tio);
    uint8_t buf[64];
    EXPECT_EQ(device.read(buf, sizeof buf), 0u);  // nothing there: returns at once
    const uint8_t frame[] = {0x00, 0x11, 0x22, 0x7E, 0xFF, 0x00};
    EXPECT_EQ(host.write(frame, sizeof frame), sizeof frame);
    uint32_t got = 0;
    for (int tries = 0; tries < 1000 && got < sizeof frame; ++tries) {
        got += device.read(buf + got, static_cast<uint32_t>(sizeof buf - got));
        if (got < sizeof frame) usleep(100);
    }
    ASSERT_EQ(got, sizeof frame);
    EXPECT_EQ(0, std::memcmp(buf, frame, sizeof frame));
    ::close(slave);
    ::close(master);
}

}  // namespace
