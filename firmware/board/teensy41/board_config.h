// Default wiring and rates of the AVC board on a Teensy 4.1 (SYSTEM.md). This is the one
// place to change a pin, a bus, a clock or an SPI mode.
#pragma once

#include <stdint.h>

namespace avc {
namespace board {

constexpr uint32_t kCpuHz = 600000000u;

// AD7928 on LPSPI4 (Teensyduino "SPI"): SCK 13, SDI (MISO) 12, SDO (MOSI) 11, PCS0 on pin 10.
constexpr uint8_t kAdcSckPin = 13;
constexpr uint8_t kAdcMisoPin = 12;
constexpr uint8_t kAdcMosiPin = 11;
constexpr uint8_t kAdcCsPin = 10;
constexpr uint32_t kAdcSpiHz = 20000000u;  // AD7928 maximum
// SCLK idles high; DIN is taken and DOUT changes on falling edges: SPI mode 2.
constexpr uint8_t kAdcSpiMode = 2;
constexpr uint8_t kAdcChannels = 8;

// MCP4922 on LPSPI3 (Teensyduino "SPI1"): SCK 27, SDI 1, SDO 26, PCS0 on pin 0; LDAC on pin 2.
constexpr uint8_t kDacSckPin = 27;
constexpr uint8_t kDacMisoPin = 1;
constexpr uint8_t kDacMosiPin = 26;
constexpr uint8_t kDacCsPin = 0;
constexpr uint8_t kDacLdacPin = 2;
constexpr uint32_t kDacSpiHz = 20000000u;  // MCP4922 maximum
constexpr uint8_t kDacSpiMode = 0;
constexpr bool kDacBuffered = false;       // VREF from a stiff 3.3 V reference

// Speed reference and vehicle bus.
constexpr uint8_t kTachPin = 3;
constexpr uint8_t kCanTxPin = 22;  // CAN1
constexpr uint8_t kCanRxPin = 23;

constexpr uint32_t kSampleRateHz = 20000u;
constexpr uint8_t kSampleTimerPriority = 0;  // highest: nothing may delay the sample

}  // namespace board
}  // namespace avc
