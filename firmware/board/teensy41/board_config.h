// Default wiring and rates of the AVC board on a Teensy 4.1 (docs/HARDWARE.md). This is
// the one place to change a pin, a bus, a clock or an SPI mode; teensy41_main.cpp
// applies every pin from here (a pin that is not a hardware chip select of its LPSPI
// stops the board at start-up with a message on USB serial).
#pragma once

#include <stdint.h>

namespace avc {
namespace board {

// AD7928 on LPSPI4 (Teensyduino "SPI"): SCK 13, SDI (MISO) 12, SDO (MOSI) 11, PCS0 on pin 10.
constexpr uint8_t kAdcSckPin = 13;
constexpr uint8_t kAdcMisoPin = 12;
constexpr uint8_t kAdcMosiPin = 11;
constexpr uint8_t kAdcCsPin = 10;
constexpr uint8_t kAdcChannels = 8;

// MCP4922 on LPSPI3 (Teensyduino "SPI1"): SCK 27, SDI 1, SDO 26, PCS0 on pin 0; LDAC on pin 2.
constexpr uint8_t kDacSckPin = 27;
constexpr uint8_t kDacMisoPin = 1;
constexpr uint8_t kDacMosiPin = 26;
constexpr uint8_t kDacCsPin = 0;
constexpr uint8_t kDacLdacPin = 2;
constexpr bool kDacBuffered = false;  // VREF from a stiff 3.3 V reference

// The SPI modes and bus timings come from the chips' needs (firmware/drivers) through
// board_timing.hpp; the LPSPI functional clock is what Teensyduino's SPI.begin() selects:
// CCM_CBCMR LPSPI_CLK_SEL(1) = PLL3 PFD0 (720 MHz), LPSPI_PODF(2) = divide by 3.
constexpr uint32_t kLpspiClockHz = 240000000u;
// MISO setup time the LPSPI needs before its sampling edge. Assumed, not taken from the
// i.MX RT1060 data sheet (not available here): 10 ns, on top of which every data-sheet
// minimum gets kTimingMarginNs (lpspi_timing.hpp). CFGR1.SAMPLE (set by Teensyduino)
// samples on the delayed SCK edge, which only adds margin.
constexpr uint32_t kLpspiInputSetupNs = 10;

// Speed inputs. The tachometer on pin 15 (pad GPIO_AD_B1_03, ALT8 GPT2_CAPTURE1): a
// 32-bit counter latched by the hardware at each edge. Pin 3 (the first prototype's
// choice) offers only a 16-bit FlexPWM capture that shares its submodule with pin 2, the
// DAC's LDAC. Pin 15 takes 3.3 V logic: a tachometer with another output level needs a
// comparator or level shifter. CAN1 on pins 22 (TX) and 23 (RX, pad GPIO_AD_B1_09, ALT2)
// through a 3.3 V transceiver to the bench's bus.
constexpr uint8_t kTachPin = 15;
constexpr uint8_t kCanTxPin = 22;
constexpr uint8_t kCanRxPin = 23;
// The capture and CAN interrupts only move latched data into rings; below the sample
// timer, above Teensyduino's USB and defaults.
constexpr uint8_t kSpeedIrqPriority = 32;

constexpr uint32_t kSampleRateHz = 20000u;
// The PIT runs from the 24 MHz oscillator (Teensyduino's IntervalTimer: 24 counts per
// microsecond); a sample rate must divide it exactly so that fs_hz is the true rate.
constexpr uint32_t kPitClockHz = 24000000u;
// NVIC priority of the sample timer (upper four bits count on the RT1062: 0, 16, ... 240).
// 16: above everything Teensyduino uses (SysTick 32, USB 112, others 128), but not 0, so a
// watchdog or fault handler of higher urgency can still preempt a stuck sample path.
constexpr uint8_t kSampleTimerPriority = 16;

}  // namespace board
}  // namespace avc
