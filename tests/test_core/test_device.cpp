// The device application over an in-memory link: every request answered exactly once
// (a transmit buffer full of events, pipelined requests and retransmissions), physical
// ranges with the field named in full, tables usable only when whole, and a bad count
// or index named as itself. Expectations come from the protocol's rules (shared/README.md),
// not from earlier output.
#include <gtest/gtest.h>
#include <string.h>

#include <memory>
#include <string>
#include <vector>

#include "avc/app/device.hpp"
#include "avc/app/frame_codec.hpp"
#include "avc/native/virtual_board.hpp"

namespace {

using Bytes = std::vector<uint8_t>;

// The host's end of the link: bytes queued for the board, everything the board wrote.
class MemoryLink final : public avc::hal::ByteLink {
public:
    uint32_t write(const uint8_t* data, uint32_t size) override {
        if (!accepting) return 0;
        out.insert(out.end(), data, data + size);
        return size;
    }
    uint32_t read(uint8_t* data, uint32_t capacity) override {
        const uint32_t n = static_cast<uint32_t>(std::min<size_t>(capacity, in.size() - at));
        if (n == 0) return 0;
        memcpy(data, in.data() + at, n);
        at += n;
        return n;
    }
    void send(const Bytes& b) { in.insert(in.end(), b.begin(), b.end()); }
    Bytes in;
    size_t at = 0;
    Bytes out;
    bool accepting = true;
};

class NullStore final : public avc::hal::FileStore {
public:
    int32_t open(const char*, bool) override { return -1; }
    int32_t write(int32_t, const uint8_t*, uint32_t) override { return -1; }
    int32_t read(int32_t, uint8_t*, uint32_t) override { return -1; }
    bool seek(int32_t, uint32_t) override { return false; }
    bool preallocate(int32_t, uint32_t) override { return false; }
    bool sync(int32_t) override { return false; }
    bool close(int32_t) override { return false; }
    bool remove(const char*) override { return false; }
    bool exists(const char*) override { return false; }
    bool entry(uint32_t, char*, uint32_t, uint32_t*) override { return false; }
    bool busy() override { return false; }
};

class TestBoard final : public avc::BoardControl {
public:
    void stop_sampling() override { ++stops; }
    bool start_sampling(float) override { return true; }
    const char* sample_rate_problem(float) override { return rate_refusal; }
    const char* rate_refusal = nullptr;
    int stops = 0;
    uint32_t uptime_ms() override { return 0; }
    uint32_t random32() override { return 7u; }
};

struct Rig {
    avc::native::VirtualBoard board;
    avc::Identifier identifier;
    avc::Device device;
    MemoryLink link;
    NullStore store;
    TestBoard control;
    avc::PathTable secondary;
    avc::ScalarTable transmissibility;
    uint8_t log_buffer[1u << 14];
    uint8_t tx_buffer[1u << 14];
    uint32_t tick = 0;
    uint16_t seq = 100;

    Rig() {
        board.wire();
        const avc_board_config_t cfg = avc::default_board_config();
        board.start(avc::sample_loop_config(cfg));
        const avc::DeviceParts parts{&board.loop, &board.controller, &board.queue, &identifier,
                                     &board.adc,  &link,             &store,       &control,
                                     &board.speed, board.speed_inputs()};
        const avc::DeviceBuffers buffers{&secondary, &transmissibility, log_buffer, sizeof(log_buffer),
                                         tx_buffer,  sizeof(tx_buffer)};
        EXPECT_TRUE(device.init(parts, buffers, avc::DeviceIdentity{"test", "test", "test", 0}, cfg));
    }
    // Whatever a test did, the chips saw every data-sheet timing kept.
    ~Rig() {
        EXPECT_EQ(board.protocol_errors(), 0u);
        EXPECT_EQ(board.adc_chip.timing().total() + board.dac_chip.timing().total(), 0u);
    }
    // Samples and main-loop passes, as the board interleaves them.
    void run(int passes) {
        for (int i = 0; i < passes; ++i) {
            for (int k = 0; k < 20; ++k) board.sample(tick++);
            device.poll();
        }
    }
    Bytes request(uint16_t s, uint8_t command, const void* payload, size_t size) const {
        avc_frame_header_t h{AVC_PROTOCOL_VERSION, AVC_KIND_REQUEST, s, 0, command, 0, 0};
        Bytes out(AVC_LINK_MAX_ENCODED);
        out.resize(avc::encode_frame(h, static_cast<const uint8_t*>(payload), size, out.data()));
        return out;
    }
    uint16_t send(uint8_t command, const void* payload = nullptr, size_t size = 0) {
        link.send(request(++seq, command, payload, size));
        return seq;
    }
};

struct Answer {
    avc_frame_header_t header;
    Bytes payload;
};

// Every frame the board wrote, by kind.
std::vector<Answer> frames(const Bytes& out, uint8_t kind) {
    avc::FrameDecoder d;
    std::vector<Answer> got;
    for (uint8_t b : out) {
        if (d.push(b) == avc::FrameResult::kFrame && d.frame().header.kind == kind) {
            got.push_back({d.frame().header, Bytes(d.frame().payload, d.frame().payload + d.frame().header.length)});
        }
    }
    return got;
}

std::vector<Answer> answers_to(const Rig& rig, uint16_t seq) {
    std::vector<Answer> out;
    for (const Answer& a : frames(rig.link.out, AVC_KIND_RESPONSE)) {
        if (a.header.ack == seq) out.push_back(a);
    }
    return out;
}

avc_msg_config_error_t error_of(const Answer& a) {
    avc_msg_config_error_t e{};
    EXPECT_EQ(a.payload.size(), sizeof(e));
    memcpy(&e, a.payload.data(), std::min(sizeof(e), a.payload.size()));
    return e;
}

// A 1 x 1 secondary path of two points, staged.
void stage_path(Rig& rig, uint8_t rows = 1, uint8_t pipelined = 0) {
    uint8_t payload[AVC_LINK_MAX_PAYLOAD];
    const avc_msg_table_chunk_t c{AVC_TABLE_SECONDARY, rows, 1, pipelined, 2, 0, 2, 0};
    memcpy(payload, &c, sizeof(c));
    float* v = reinterpret_cast<float*>(payload + sizeof(c));
    const float freqs[2] = {100.0f, 8000.0f};
    for (int k = 0; k < 2; ++k) {
        *v++ = freqs[k];
        for (int r = 0; r < rows; ++r) {
            *v++ = 0.1f;
            *v++ = 0.0f;
        }
    }
    const uint16_t s = rig.send(AVC_CMD_TABLE_WRITE, payload, sizeof(c) + 2u * (1u + 2u * rows) * 4u);
    rig.run(2);
    ASSERT_EQ(answers_to(rig, s).size(), 1u);
    ASSERT_EQ(answers_to(rig, s)[0].header.status, AVC_LINK_OK);
}

avc_msg_config_t good_config(uint8_t n_sensors = 1) {
    avc_msg_config_t m{};
    m.board = avc::default_board_config();
    m.controller = avc::default_config();
    m.controller.n_sensors = n_sensors;
    return m;
}

TEST(Device, AnAnswerSurvivesATransmitBufferFullOfEvents) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    // The host is not reading, and sends garbage: every bad frame makes an event, far more
    // than the 16 KB transmit buffer holds. Then a request.
    rig->link.accepting = false;
    for (int i = 0; i < 4000; ++i) rig->link.send(Bytes{0x11, 0x00});
    const avc_msg_rpm_t m{2500.0f, 0, 0, {0, 0}};
    const uint16_t s = rig->send(AVC_CMD_SET_RPM, &m, sizeof(m));
    rig->run(10);
    rig->link.accepting = true;
    rig->run(20);
    const auto got = answers_to(*rig, s);
    ASSERT_EQ(got.size(), 1u);
    EXPECT_EQ(got[0].header.status, AVC_LINK_OK);
    EXPECT_EQ(rig->device.rpm(), 2500.0f);
    EXPECT_GT(rig->device.link_counters().tx_dropped_frames, 0u);  // events were dropped, answers not
    // Its retransmission is answered again, with the same answer, and not done twice.
    rig->link.send(rig->request(s, AVC_CMD_SET_RPM, &m, sizeof(m)));
    rig->run(4);
    const auto again = answers_to(*rig, s);
    ASSERT_EQ(again.size(), 2u);
    EXPECT_EQ(again[1].header.seq, again[0].header.seq);  // the same bytes, the same frame number
    EXPECT_EQ(rig->device.link_counters().rx_retransmissions, 1u);
}

TEST(Device, ARetransmissionAfterPipelinedRequestsGetsItsOwnAnswer) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    stage_path(*rig);
    const avc_msg_config_t cfg = good_config();
    // SET_CONFIG is answered once the sample loop holds; STATUS at once. Both in one pass.
    const uint16_t set = rig->send(AVC_CMD_SET_CONFIG, &cfg, sizeof(cfg));
    const uint16_t status = rig->send(AVC_CMD_STATUS);
    rig->run(4);
    ASSERT_EQ(answers_to(*rig, set).size(), 1u);
    ASSERT_EQ(answers_to(*rig, status).size(), 1u);
    EXPECT_EQ(answers_to(*rig, set)[0].header.status, AVC_LINK_OK);
    // The host lost STATUS's answer and sends it again: it must get a STATUS answer.
    rig->link.send(rig->request(status, AVC_CMD_STATUS, nullptr, 0));
    rig->run(2);
    const auto got = answers_to(*rig, status);
    ASSERT_EQ(got.size(), 2u);
    EXPECT_EQ(got[1].header.command, AVC_CMD_STATUS);
    EXPECT_EQ(got[1].payload.size(), sizeof(avc_msg_status_t));
    // And the SET_CONFIG retransmitted now is answered from the cache, not applied again:
    // a configuration restarts the controller's sample count, which keeps growing here.
    avc_status_t before{};
    rig->board.controller.status(&before);
    ASSERT_GT(before.samples, 0u);
    rig->link.send(rig->request(set, AVC_CMD_SET_CONFIG, &cfg, sizeof(cfg)));
    rig->run(2);
    const auto again = answers_to(*rig, set);
    ASSERT_EQ(again.size(), 2u);
    EXPECT_EQ(again[1].header.seq, again[0].header.seq);  // the cached bytes, the same frame number
    EXPECT_EQ(again[1].header.command, AVC_CMD_SET_CONFIG);
    EXPECT_EQ(rig->device.link_counters().rx_retransmissions, 2u);
    avc_status_t after{};
    rig->board.controller.status(&after);
    EXPECT_EQ(after.samples, before.samples + 40u);
}

// Sends a board-only SET_CONFIG; returns the answer's status.
uint8_t set_board(Rig& rig, const avc_board_config_t& board) {
    avc_msg_config_t m{};
    m.board = board;
    m.controller = avc::default_config();
    m.flags = AVC_SET_CONFIG_BOARD_ONLY;
    const uint16_t s = rig.send(AVC_CMD_SET_CONFIG, &m, sizeof(m));
    rig.run(2);
    const auto got = answers_to(rig, s);
    return got.size() == 1 ? got[0].header.status : 0xFF;
}

avc_gearbox_t six_speed() {
    avc_gearbox_t g{};
    g.n_gears = 6;
    const float pinion[6] = {13, 19, 25, 29, 33, 37};
    const float wheel[6] = {47, 41, 37, 31, 27, 23};
    for (int i = 0; i < 6; ++i) {
        g.pinion_teeth[i] = pinion[i];
        g.wheel_teeth[i] = wheel[i];
    }
    g.final_pinion_teeth = 17;
    g.final_wheel_teeth = 71;
    return g;
}

TEST(Device, AGearTheGearboxDoesNotHaveIsRefusedByName) {
    auto rig = std::make_unique<Rig>();
    auto refused = [&](uint8_t gear, float hi) {
        const avc_msg_rpm_t m{1000.0f, gear, 0, {0, 0}};
        const uint16_t s = rig->send(AVC_CMD_SET_RPM, &m, sizeof(m));
        rig->run(2);
        const auto got = answers_to(*rig, s);
        ASSERT_EQ(got.size(), 1u);
        EXPECT_EQ(got[0].header.status, AVC_LINK_ERR_RANGE) << "gear " << int(gear);
        const avc_msg_config_error_t e = error_of(got[0]);
        EXPECT_STREQ(e.field, "gear");
        EXPECT_EQ(e.has_range, 1u);
        EXPECT_EQ(e.hi, hi);
    };
    // No gearbox described: only gear 0 (not known).
    refused(1, 0.0f);
    avc_board_config_t board = avc::default_board_config();
    board.gearbox = six_speed();
    ASSERT_EQ(set_board(*rig, board), AVC_LINK_OK);
    for (uint8_t gear : {7, 11, 255}) refused(gear, 6.0f);
    const avc_msg_rpm_t fourth{1000.0f, 4, 0, {0, 0}};
    const uint16_t ok = rig->send(AVC_CMD_SET_RPM, &fourth, sizeof(fourth));
    rig->run(2);
    EXPECT_EQ(answers_to(*rig, ok)[0].header.status, AVC_LINK_OK);
    EXPECT_EQ(rig->device.gear(), 4);
    const avc_msg_rpm_t fast{1.0e6f, 3, 0, {0, 0}};
    const uint16_t s = rig->send(AVC_CMD_SET_RPM, &fast, sizeof(fast));
    rig->run(2);
    EXPECT_STREQ(error_of(answers_to(*rig, s)[0]).field, "rpm");
    EXPECT_EQ(rig->device.rpm(), 1000.0f);
    // A bad gearbox is refused by its field in full.
    board.gearbox.wheel_teeth[2] = 0.0f;
    avc_msg_config_t m{};
    m.board = board;
    m.controller = avc::default_config();
    m.flags = AVC_SET_CONFIG_BOARD_ONLY;
    const uint16_t bad = rig->send(AVC_CMD_SET_CONFIG, &m, sizeof(m));
    rig->run(2);
    const avc_msg_config_error_t e = error_of(answers_to(*rig, bad)[0]);
    EXPECT_STREQ(e.field, "board.gearbox.wheel_teeth");
    EXPECT_EQ(e.index, 2);
}

TEST(Device, WithATachometerTheHostSendsTheGearOnly) {
    auto rig = std::make_unique<Rig>();
    avc_board_config_t board = avc::default_board_config();
    board.gearbox = six_speed();
    board.speed.source = AVC_SPEED_TACH;
    ASSERT_EQ(set_board(*rig, board), AVC_LINK_OK);
    const avc_msg_rpm_t both{2000.0f, 3, 0, {0, 0}};
    uint16_t s = rig->send(AVC_CMD_SET_RPM, &both, sizeof(both));
    rig->run(2);
    const avc_msg_config_error_t e = error_of(answers_to(*rig, s)[0]);
    EXPECT_EQ(answers_to(*rig, s)[0].header.status, AVC_LINK_ERR_STATE);
    EXPECT_STREQ(e.field, "board.speed.source");
    const avc_msg_rpm_t gear_only{0.0f, 3, AVC_RPM_GEAR_ONLY, {0, 0}};
    s = rig->send(AVC_CMD_SET_RPM, &gear_only, sizeof(gear_only));
    rig->run(2);
    EXPECT_EQ(answers_to(*rig, s)[0].header.status, AVC_LINK_OK);
    avc_msg_status_t st{};
    rig->device.status(&st);
    EXPECT_EQ(st.speed.source, static_cast<uint32_t>(AVC_SPEED_TACH));
    EXPECT_EQ(st.speed.gear, 3u);
    EXPECT_EQ(st.speed.valid, 0u);  // no edge yet
    // A start on a source that gives no speed is refused: the harmonics would sit on
    // stale frequencies.
    stage_path(*rig);
    avc_msg_config_t m = good_config();
    m.board = board;
    const uint16_t c = rig->send(AVC_CMD_SET_CONFIG, &m, sizeof(m));
    rig->run(3);
    ASSERT_EQ(answers_to(*rig, c)[0].header.status, AVC_LINK_OK);
    const avc_msg_control_t start{AVC_CONTROL_START, {0, 0, 0}};
    s = rig->send(AVC_CMD_CONTROL, &start, sizeof(start));
    rig->run(2);
    EXPECT_EQ(answers_to(*rig, s)[0].header.status, AVC_LINK_ERR_STATE);
    EXPECT_STREQ(error_of(answers_to(*rig, s)[0]).field, "speed");
}

TEST(Device, AbsurdSettingsAreRefusedWithTheFieldInFullAndItsRange) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    stage_path(*rig);
    struct Case {
        const char* field;
        void (*edit)(avc_msg_config_t&);
    };
    const Case cases[] = {
        // 3e38 s would pass a finiteness check and overflow the sample count to zero.
        {"controller.level_average_s", [](avc_msg_config_t& m) { m.controller.level_average_s = 3e38f; }},
        // would park the DAC at code 0 instead of V_DC
        {"controller.amp_gain", [](avc_msg_config_t& m) { m.controller.amp_gain = 3e38f; }},
        {"controller.guard_retake_fraction", [](avc_msg_config_t& m) { m.controller.guard_retake_fraction = 2.0f; }},
        {"controller.stuck_time_s", [](avc_msg_config_t& m) { m.controller.stuck_time_s = 1e9f; }},
        {"board.bias_time_s", [](avc_msg_config_t& m) { m.board.bias_time_s = 1e9f; }},
        {"board.log_sync_blocks", [](avc_msg_config_t& m) { m.board.log_sync_blocks = 0xFFFFFFFFu; }},
        {"board.fs_hz", [](avc_msg_config_t& m) { m.board.fs_hz = m.controller.fs_hz = 190000.0f; }},
    };
    for (const Case& c : cases) {
        avc_msg_config_t m = good_config();
        c.edit(m);
        const uint16_t s = rig->send(AVC_CMD_SET_CONFIG, &m, sizeof(m));
        rig->run(3);
        const auto got = answers_to(*rig, s);
        ASSERT_EQ(got.size(), 1u) << c.field;
        EXPECT_NE(got[0].header.status, AVC_LINK_OK) << c.field;
        const avc_msg_config_error_t e = error_of(got[0]);
        EXPECT_STREQ(e.field, c.field);
        EXPECT_EQ(e.has_range, 1u) << c.field;
        EXPECT_LT(e.lo, e.hi) << c.field;
    }
    EXPECT_FALSE(rig->board.controller.configured());  // nothing was applied
}

TEST(Device, ABadCountOrIndexIsNamedAsItselfNotAsATableMismatch) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    stage_path(*rig, 7);  // a 7 x 1 table
    struct Case {
        const char* field;
        int32_t n_sensors, n_actuators, siso;
    };
    const Case cases[] = {{"controller.n_sensors", 9, 1, 0},
                          {"controller.n_actuators", 7, 3, 0},
                          {"controller.siso_sensor", 7, 1, 12}};
    for (const Case& c : cases) {
        avc_msg_config_t m = good_config(7);
        m.controller.n_sensors = c.n_sensors;
        m.controller.n_actuators = c.n_actuators;
        m.controller.siso_sensor = c.siso;
        const uint16_t s = rig->send(AVC_CMD_SET_CONFIG, &m, sizeof(m));
        rig->run(2);
        const auto got = answers_to(*rig, s);
        ASSERT_EQ(got.size(), 1u);
        EXPECT_EQ(got[0].header.status, AVC_LINK_ERR_CONFIG) << c.field;
        EXPECT_STREQ(error_of(got[0]).field, c.field);
    }
}

TEST(Device, ErrorFieldNamesArriveWhole) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    avc_msg_config_t m = good_config();
    m.flags = AVC_SET_CONFIG_BOARD_ONLY;
    m.board.sensor_channel[1] = m.board.sensor_channel[0];
    const uint16_t s = rig->send(AVC_CMD_SET_CONFIG, &m, sizeof(m));
    rig->run(2);
    const avc_msg_config_error_t e = error_of(answers_to(*rig, s)[0]);
    EXPECT_STREQ(e.field, "board.sensor_channel");
    EXPECT_EQ(e.index, 1);
    EXPECT_STREQ(e.reason, "two sensors on one channel");
}

TEST(Device, ATableWithAMissingChunkIsNeverUsed) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    // 40 points in three chunks (15, 15, 10): the middle one never arrives.
    auto chunk = [&](uint16_t first, uint16_t count) {
        uint8_t payload[AVC_LINK_MAX_PAYLOAD];
        const avc_msg_table_chunk_t c{AVC_TABLE_SECONDARY, 1, 1, 0, 40, first, count, 0};
        memcpy(payload, &c, sizeof(c));
        float* v = reinterpret_cast<float*>(payload + sizeof(c));
        for (uint16_t k = 0; k < count; ++k) {
            *v++ = 100.0f + 100.0f * static_cast<float>(first + k);
            *v++ = 0.1f;
            *v++ = 0.0f;
        }
        const uint16_t s = rig->send(AVC_CMD_TABLE_WRITE, payload, sizeof(c) + count * 12u);
        rig->run(2);
        return answers_to(*rig, s)[0].header.status;
    };
    ASSERT_EQ(chunk(0, 15), AVC_LINK_OK);
    ASSERT_EQ(chunk(30, 10), AVC_LINK_OK);  // the last chunk: formerly this made the table "complete"
    const avc_msg_table_read_t r{AVC_TABLE_SECONDARY, {0, 0, 0}, 0, 15};
    uint16_t s = rig->send(AVC_CMD_TABLE_READ, &r, sizeof(r));
    rig->run(2);
    EXPECT_EQ(answers_to(*rig, s)[0].header.status, AVC_LINK_ERR_NOT_FOUND);
    const avc_msg_config_t cfg = good_config();
    s = rig->send(AVC_CMD_SET_CONFIG, &cfg, sizeof(cfg));
    rig->run(3);
    const auto got = answers_to(*rig, s);
    ASSERT_EQ(got.size(), 1u);
    EXPECT_EQ(got[0].header.status, AVC_LINK_ERR_STATE);
    EXPECT_STREQ(error_of(got[0]).field, "secondary_path");
    EXPECT_FALSE(rig->board.controller.configured());
    // The refusal dropped the partial table: a late chunk no longer completes it; the
    // table sent again in full does, and the configuration goes in.
    EXPECT_EQ(chunk(15, 15), AVC_LINK_ERR_RANGE);
    ASSERT_EQ(chunk(0, 15), AVC_LINK_OK);
    ASSERT_EQ(chunk(15, 15), AVC_LINK_OK);
    ASSERT_EQ(chunk(30, 10), AVC_LINK_OK);
    s = rig->send(AVC_CMD_SET_CONFIG, &cfg, sizeof(cfg));
    rig->run(3);
    EXPECT_EQ(answers_to(*rig, s)[0].header.status, AVC_LINK_OK);
    EXPECT_TRUE(rig->board.controller.configured());
}

}  // namespace

TEST(Device, BusPipelineCannotMoveTheLoopDelayUnderAConfiguredTable) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    stage_path(*rig, 7);
    avc_msg_config_t m = good_config(7);
    uint16_t s = rig->send(AVC_CMD_SET_CONFIG, &m, sizeof(m));
    rig->run(2);
    ASSERT_EQ(answers_to(*rig, s)[0].header.status, AVC_LINK_OK);
    // Board settings alone, the controller kept: refused, the running board unchanged.
    m.flags = AVC_SET_CONFIG_BOARD_ONLY;
    m.board.bus_pipeline = 1;
    s = rig->send(AVC_CMD_SET_CONFIG, &m, sizeof(m));
    rig->run(2);
    const auto got = answers_to(*rig, s);
    ASSERT_EQ(got.size(), 1u);
    EXPECT_EQ(got[0].header.status, AVC_LINK_ERR_STATE);
    const avc_msg_config_error_t e = error_of(got[0]);
    EXPECT_STREQ(e.field, "board.bus_pipeline");
    EXPECT_EQ(rig->device.board_config().bus_pipeline, 0);
    // With the configuration and a table measured that way it is taken.
    stage_path(*rig, 7, 1);
    m.flags = 0;
    s = rig->send(AVC_CMD_SET_CONFIG, &m, sizeof(m));
    rig->run(2);
    EXPECT_EQ(answers_to(*rig, s)[0].header.status, AVC_LINK_OK);
    EXPECT_EQ(rig->device.board_config().bus_pipeline, 1);
}

TEST(Device, AStagedTableMeasuredWithTheOtherBusPipelineIsRefused) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    stage_path(*rig, 7);  // staged as measured polled (the chunk's pipelined flag 0)
    avc_msg_config_t m = good_config(7);
    m.board.bus_pipeline = 1;
    uint16_t s = rig->send(AVC_CMD_SET_CONFIG, &m, sizeof(m));
    rig->run(2);
    auto got = answers_to(*rig, s);
    ASSERT_EQ(got.size(), 1u);
    EXPECT_EQ(got[0].header.status, AVC_LINK_ERR_RANGE);
    EXPECT_STREQ(error_of(got[0]).field, "secondary_path");
    EXPECT_EQ(rig->device.board_config().bus_pipeline, 0);  // nothing applied
    m.board.bus_pipeline = 0;
    stage_path(*rig, 7);  // the refusal dropped the table staged for it: sent again
    s = rig->send(AVC_CMD_SET_CONFIG, &m, sizeof(m));
    rig->run(2);
    EXPECT_EQ(answers_to(*rig, s)[0].header.status, AVC_LINK_OK);
}

namespace {

// One request through the main loop, and its one answer.
Answer answer_to(Rig& rig, uint8_t command, const void* payload, uint32_t size, int passes = 3) {
    const uint16_t s = rig.send(command, payload, size);
    rig.run(passes);
    const std::vector<Answer> got = answers_to(rig, s);
    EXPECT_EQ(got.size(), 1u);
    return got.empty() ? Answer{} : got[0];
}

uint8_t set_config_status(Rig& rig, const avc_msg_config_t& m) {
    return answer_to(rig, AVC_CMD_SET_CONFIG, &m, sizeof(m)).header.status;
}

// AVC_LINK_OK when the table is staged whole, AVC_LINK_ERR_NOT_FOUND when nothing is.
uint8_t table_read_status(Rig& rig, uint8_t table) {
    const avc_msg_table_read_t r{table, {0, 0, 0}, 0, 2};
    return answer_to(rig, AVC_CMD_TABLE_READ, &r, sizeof(r)).header.status;
}

}  // namespace

TEST(Device, ARefusedTransmissibilityTableTakesNothingElseWithIt) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    stage_path(*rig, 7);
    const avc_msg_config_t m = good_config(7);
    ASSERT_EQ(set_config_status(*rig, m), AVC_LINK_OK);
    // A transmissibility table, then a configuration that uses it, refused.
    uint8_t payload[AVC_LINK_MAX_PAYLOAD];
    const avc_msg_table_chunk_t c{AVC_TABLE_TRANSMISSIBILITY, 1, 1, 0, 2, 0, 2, 0};
    memcpy(payload, &c, sizeof(c));
    const float ratio[6] = {100.0f, 0.5f, 0.0f, 8000.0f, 0.5f, 0.0f};
    memcpy(payload + sizeof(c), ratio, sizeof(ratio));
    ASSERT_EQ(answer_to(*rig, AVC_CMD_TABLE_WRITE, payload, sizeof(c) + sizeof(ratio)).header.status, AVC_LINK_OK);
    avc_msg_config_t bad = m;
    bad.flags = AVC_SET_CONFIG_USE_TRANSMISSIBILITY;
    bad.controller.tau_s = -1.0f;
    ASSERT_EQ(set_config_status(*rig, bad), AVC_LINK_ERR_CONFIG);
    // The transmissibility sent with it is gone; the applied secondary path stays staged.
    EXPECT_EQ(table_read_status(*rig, AVC_TABLE_TRANSMISSIBILITY), AVC_LINK_ERR_NOT_FOUND);
    EXPECT_EQ(table_read_status(*rig, AVC_TABLE_SECONDARY), AVC_LINK_OK);
    EXPECT_EQ(set_config_status(*rig, m), AVC_LINK_OK);
}

TEST(Device, AConfigurationDuringAnIdentificationIsRefusedAndTheMeasurementGoesOn) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    avc_msg_ident_t id{};
    id.log_spacing = 1;
    id.n_actuators = 1;
    id.n_points = 4;
    id.f_start_hz = 500.0f;
    id.f_stop_hz = 1000.0f;
    id.amplitude_v = 1.0f;
    id.settle_s = 0.01f;
    id.measure_s = 0.01f;
    id.v_dc = 60.0f;
    id.amp_gain = 40.0f;
    id.dac_vref = 3.3f;
    ASSERT_EQ(answer_to(*rig, AVC_CMD_IDENT_START, &id, sizeof(id), 2).header.status, AVC_LINK_OK);
    ASSERT_EQ(rig->identifier.state(), AVC_IDENT_RUNNING);
    const avc_msg_config_t m = good_config(7);
    const Answer got = answer_to(*rig, AVC_CMD_SET_CONFIG, &m, sizeof(m), 2);
    EXPECT_EQ(got.header.status, AVC_LINK_ERR_STATE);
    EXPECT_STREQ(error_of(got).field, "secondary_path");
    EXPECT_EQ(rig->identifier.state(), AVC_IDENT_RUNNING);
    EXPECT_FALSE(rig->board.controller.configured());
}

TEST(Device, ARateTheBoardLayerCannotRunIsRefusedBeforeTheTimerStops) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    rig->control.rate_refusal = "this board samples at its start rate only";
    avc_msg_config_t m = good_config();
    m.board.fs_hz = 25000.0f;
    m.flags = AVC_SET_CONFIG_BOARD_ONLY;
    const Answer got = answer_to(*rig, AVC_CMD_SET_CONFIG, &m, sizeof(m), 2);
    EXPECT_EQ(got.header.status, AVC_LINK_ERR_RANGE);
    EXPECT_STREQ(error_of(got).field, "board.fs_hz");
    EXPECT_EQ(rig->control.stops, 0);
    EXPECT_EQ(rig->device.board_config().fs_hz, 20000.0f);
    rig->control.rate_refusal = nullptr;  // a board that can: the timer restarts at the rate
    EXPECT_EQ(set_config_status(*rig, m), AVC_LINK_OK);
    EXPECT_EQ(rig->control.stops, 1);
    EXPECT_EQ(rig->device.board_config().fs_hz, 25000.0f);
}

TEST(Device, ARefusedConfigurationLeavesNoTableForALaterOne) {
    auto rig = std::make_unique<Rig>();
    rig->run(2);
    stage_path(*rig, 7);
    const avc_msg_config_t m = good_config(7);
    ASSERT_EQ(set_config_status(*rig, m), AVC_LINK_OK);
    // Refused without a new table: the staged one is the running controller's and stays.
    avc_msg_config_t bad = m;
    bad.controller.tau_s = -1.0f;
    ASSERT_EQ(set_config_status(*rig, bad), AVC_LINK_ERR_CONFIG);
    ASSERT_EQ(set_config_status(*rig, m), AVC_LINK_OK);
    // A new table of the wrong shape (7 x 1 for a 3-sensor controller) with a refused
    // configuration: a later configuration that sends no table must not find it staged.
    stage_path(*rig, 7);
    const avc_msg_config_t three = good_config(3);
    const Answer got = answer_to(*rig, AVC_CMD_SET_CONFIG, &three, sizeof(three));
    ASSERT_EQ(got.header.status, AVC_LINK_ERR_RANGE);
    EXPECT_STREQ(error_of(got).field, "secondary_path");
    EXPECT_EQ(table_read_status(*rig, AVC_TABLE_SECONDARY), AVC_LINK_ERR_NOT_FOUND);  // nothing staged
    EXPECT_TRUE(rig->board.controller.configured());  // the running controller as it was
    EXPECT_EQ(rig->board.controller.config().n_sensors, 7);
}
