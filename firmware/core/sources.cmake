# Firmware sources, one list for the native and the ARM builds.
set(AVC_FIRMWARE_DIR ${CMAKE_CURRENT_LIST_DIR}/..)
set(AVC_CORE_DIR ${CMAKE_CURRENT_LIST_DIR})
set(AVC_CORE_SOURCES
    ${AVC_CORE_DIR}/src/controller.cpp
    ${AVC_CORE_DIR}/src/path_tracker.cpp
    ${AVC_CORE_DIR}/src/variable_step.cpp
    ${AVC_CORE_DIR}/src/validate.cpp)
# Drivers, the sample loop and the device application: everything the board runs besides
# the board layer, plus the board's portable bus-timing arithmetic (no Teensyduino).
set(AVC_APP_SOURCES
    ${AVC_FIRMWARE_DIR}/drivers/src/ad7928.cpp
    ${AVC_FIRMWARE_DIR}/drivers/src/mcp4922.cpp
    ${AVC_FIRMWARE_DIR}/app/src/sample_loop.cpp
    ${AVC_FIRMWARE_DIR}/app/src/can_signal.cpp
    ${AVC_FIRMWARE_DIR}/app/src/speed_tracker.cpp
    ${AVC_FIRMWARE_DIR}/app/src/harmonic_meter.cpp
    ${AVC_FIRMWARE_DIR}/app/src/identifier.cpp
    ${AVC_FIRMWARE_DIR}/app/src/frame_codec.cpp
    ${AVC_FIRMWARE_DIR}/app/src/log_writer.cpp
    ${AVC_FIRMWARE_DIR}/app/src/log_session.cpp
    ${AVC_FIRMWARE_DIR}/app/src/link_server.cpp
    ${AVC_FIRMWARE_DIR}/app/src/stream_sender.cpp
    ${AVC_FIRMWARE_DIR}/app/src/staged_tables.cpp
    ${AVC_FIRMWARE_DIR}/app/src/device_error.cpp
    ${AVC_FIRMWARE_DIR}/app/src/board_settings.cpp
    ${AVC_FIRMWARE_DIR}/app/src/device.cpp
    ${AVC_FIRMWARE_DIR}/board/teensy41/lpspi_timing.cpp)
set(AVC_FIRMWARE_INCLUDES
    ${AVC_CORE_DIR}/include
    ${AVC_FIRMWARE_DIR}/../shared
    ${AVC_FIRMWARE_DIR}/hal/include
    ${AVC_FIRMWARE_DIR}/drivers/include
    ${AVC_FIRMWARE_DIR}/app/include
    ${AVC_FIRMWARE_DIR}/native/include
    ${AVC_FIRMWARE_DIR}/board/teensy41)
