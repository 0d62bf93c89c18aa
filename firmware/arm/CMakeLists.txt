# Cross-build of the control core for the Teensy's Cortex-M7 with Debian's toolchain:
# proves the core builds without exceptions, RTTI or heap, and reports its size.
cmake_minimum_required(VERSION 3.18)
project(avc_arm CXX C)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_BUILD_TYPE Release)
set(CMAKE_CXX_FLAGS_RELEASE "-O2")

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
