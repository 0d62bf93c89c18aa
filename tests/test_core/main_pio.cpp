// Entry point for PlatformIO's native test runner (`pio test -e native`), which wants
// the suite to bring its own main(). The CMake/ctest build links gtest_main instead and
// does not compile this file.
#ifdef PIO_UNIT_TESTING
#include <gtest/gtest.h>

int main(int argc, char** argv) {
    ::testing::InitGoogleTest(&argc, argv);
    return RUN_ALL_TESTS();
}
#endif
