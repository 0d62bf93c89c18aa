# Cross-build of the control core for the Teensy's Cortex-M7 with Debian's toolchain:
# proves the core builds without exceptions, RTTI or heap, and reports its size.
cmake_minimum_required(VERSION 3.18)
project(avc_arm CXX C)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_BUILD_TYPE Release)
set(CMAKE_CXX_FLAGS_RELEASE "-O3")

include(${CMAKE_CURRENT_LIST_DIR}/../core/sources.cmake)
set(AVC_FIRMWARE_FLAGS -Wall -Wextra -Wshadow -Wdouble-promotion -Werror
    -fno-exceptions -fno-rtti -fno-math-errno -fno-threadsafe-statics
    -ffunction-sections -fdata-sections)

add_library(avc_control_m7 STATIC ${AVC_CORE_SOURCES} ${AVC_APP_SOURCES})
target_include_directories(avc_control_m7 PUBLIC ${AVC_FIRMWARE_INCLUDES})
target_compile_options(avc_control_m7 PRIVATE ${AVC_FIRMWARE_FLAGS})

# A linked image that configures and steps a controller: every symbol the core needs
# must resolve without the C++ runtime's exception or RTTI support.
add_executable(core_size_probe.elf size_probe.cpp)
target_compile_options(core_size_probe.elf PRIVATE ${AVC_FIRMWARE_FLAGS})
target_link_libraries(core_size_probe.elf PRIVATE avc_control_m7)
target_link_options(core_size_probe.elf PRIVATE -Wl,--gc-sections)
add_custom_command(TARGET core_size_probe.elf POST_BUILD
                   COMMAND arm-none-eabi-size -A core_size_probe.elf
                   COMMAND arm-none-eabi-size -B $<TARGET_FILE:avc_control_m7>
                   VERBATIM)

# Bare-metal image for QEMU's mps2-an500 (Cortex-M7): the full per-sample path with an
# emulated SPI peer, instruction counts through SysTick under -icount (avc bench m7).
add_executable(m7_bench.elf qemu/startup.cpp qemu/m7_bench.cpp)
target_compile_options(m7_bench.elf PRIVATE ${AVC_FIRMWARE_FLAGS})
target_link_libraries(m7_bench.elf PRIVATE avc_control_m7 m)
target_link_options(m7_bench.elf PRIVATE -nostartfiles -T ${CMAKE_CURRENT_LIST_DIR}/qemu/mps2_an500.ld
                    -Wl,--gc-sections)
set_target_properties(m7_bench.elf PROPERTIES LINK_DEPENDS ${CMAKE_CURRENT_LIST_DIR}/qemu/mps2_an500.ld)

# The part of the Teensy 4.1 board layer that needs no Teensyduino header (register-level
# LPSPI, DWT clock): compiled here with the board's flags so CI checks it. The Arduino glue
# (teensy41_main.cpp) needs Teensyduino and is built by PlatformIO only.
add_library(avc_board_teensy41 STATIC ${AVC_FIRMWARE_DIR}/board/teensy41/lpspi_bus.cpp
            ${AVC_FIRMWARE_DIR}/board/teensy41/gpt_capture.cpp ${AVC_FIRMWARE_DIR}/board/teensy41/flexcan_bus.cpp)
target_include_directories(avc_board_teensy41 PUBLIC ${AVC_FIRMWARE_INCLUDES} ${AVC_FIRMWARE_DIR}/board/teensy41)
target_compile_options(avc_board_teensy41 PRIVATE ${AVC_FIRMWARE_FLAGS})
