# Native build: the control core (static), its C ABI as a shared library for Python,
# and the GoogleTest unit tests. The ARM cross-build uses firmware/arm/toolchain.cmake
# with firmware/arm as its source directory (see Makefile target `arm`).
cmake_minimum_required(VERSION 3.18)
project(avc_toolkit CXX C)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(AVC_BUILD_TESTS "Build the GoogleTest unit tests" ON)

execute_process(COMMAND git describe --always --dirty
                WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
                OUTPUT_VARIABLE AVC_BUILD_ID OUTPUT_STRIP_TRAILING_WHITESPACE
                ERROR_QUIET)
if(NOT AVC_BUILD_ID)
  set(AVC_BUILD_ID unknown)
endif()

include(firmware/core/sources.cmake)

# Flags the board build uses too: no exceptions, no RTTI, warnings are errors.
set(AVC_FIRMWARE_FLAGS -Wall -Wextra -Wshadow -Wdouble-promotion -Werror
    -fno-exceptions -fno-rtti -fno-math-errno)

add_library(avc_control STATIC ${AVC_CORE_SOURCES} ${AVC_APP_SOURCES})
target_include_directories(avc_control PUBLIC ${AVC_FIRMWARE_INCLUDES})
target_compile_options(avc_control PRIVATE ${AVC_FIRMWARE_FLAGS})

# Native-only HAL pieces (POSIX byte link and file store).
add_library(avc_native_io STATIC firmware/native/src/posix_io.cpp)
target_link_libraries(avc_native_io PUBLIC avc_control)
target_compile_options(avc_native_io PRIVATE ${AVC_FIRMWARE_FLAGS})

add_library(avc_core SHARED firmware/abi/avc_core_abi.cpp)
target_include_directories(avc_core PUBLIC firmware/abi)
target_link_libraries(avc_core PRIVATE avc_control avc_native_io)
target_compile_options(avc_core PRIVATE ${AVC_FIRMWARE_FLAGS})
target_compile_definitions(avc_core PRIVATE AVC_BUILD_ID="${AVC_BUILD_ID}")
set_target_properties(avc_core PROPERTIES CXX_VISIBILITY_PRESET default)

# The simulator's closed-loop kernel: plant, sensor chain, virtual chips and the
# firmware sample loop in one compiled loop (sim/kernel).
add_library(avc_sim SHARED sim/kernel/sim_kernel.cpp)
target_include_directories(avc_sim PUBLIC sim/kernel)
target_link_libraries(avc_sim PRIVATE avc_control avc_native_io)
target_compile_options(avc_sim PRIVATE -O3 -fopenmp-simd -Wall -Wextra -Werror -fno-exceptions -fno-rtti)

if(AVC_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  file(GLOB AVC_NATIVE_TESTS CONFIGURE_DEPENDS tests/test_core/test_*.cpp)
  # The board's register-level LPSPI code runs natively against a register block in RAM
  # (its bounded waits are what the tests check; nothing there needs Teensyduino).
  add_executable(core_tests ${AVC_NATIVE_TESTS} firmware/board/teensy41/lpspi_bus.cpp
                 firmware/board/teensy41/gpt_capture.cpp firmware/board/teensy41/flexcan_bus.cpp)
  target_include_directories(core_tests PRIVATE tests/test_core)
  target_link_libraries(core_tests PRIVATE avc_control avc_native_io GTest::gtest GTest::gtest_main)
  target_compile_options(core_tests PRIVATE -Wall -Wextra -Werror)
  if(AVC_LONG_TEST_SAMPLES)
    target_compile_definitions(core_tests PRIVATE AVC_LONG_TEST_SAMPLES=${AVC_LONG_TEST_SAMPLES})
  endif()
  gtest_discover_tests(core_tests DISCOVERY_TIMEOUT 60)
endif()
