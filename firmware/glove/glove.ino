// cathsense reference glove firmware: six vibrotactile channels on an ESP32 (Arduino core 3.x).
//
// Implements docs/glove-protocol.md. The protocol (codec glove_protocol.c, device behaviour
// glove_core.c) is portable C shared with the Cortex-M board layer in mps2/, which
// tests/glove/test_firmware_qemu.py builds with gcc-arm-none-eabi and runs under QEMU;
// this sketch is only the ESP32 board layer: clock, UART and motor drivers.
// Select the driver at compile time:
//   -DGLOVE_DRIVER_ERM        PWM-driven ERM motors (through a MOSFET/driver per channel)
//   -DGLOVE_DRIVER_LRA        DRV2605L LRA drivers, one per channel behind a TCA9548A mux
//   -DGLOVE_DRIVER_VOICECOIL  voice-coil tactors: PWM carrier -> RC low-pass -> amplifier
// Safety: every motor is off at boot, after ALL_OFF, and whenever no valid frame has
// arrived for 100 ms (the watchdog). Commands are only obeyed after a HELLO whose major
// version matches.
#include <Arduino.h>

#include "glove_core.h"

#if !defined(GLOVE_DRIVER_ERM) && !defined(GLOVE_DRIVER_LRA) && !defined(GLOVE_DRIVER_VOICECOIL)
#define GLOVE_DRIVER_ERM
#endif

static const uint32_t BAUD = 1000000;
// Channel order is the host's MOTOR_NAMES: palm_centre, index_fingertip, little_finger_root,
// thumb_root, middle_finger_root, thenar_eminence.
static const uint8_t PINS[GLOVE_CHANNELS] = {25, 26, 27, 14, 12, 13};

static glove_core_t core;

// ---------------------------------------------------------------------------------------
#if defined(GLOVE_DRIVER_ERM)
static const uint8_t ACTUATOR = GLOVE_ACT_ERM;
static const uint16_t MAX_FREQ_DHZ = 0;  // the frequency is ignored: nothing to refuse
// ERMs take a DC level: PWM at 20 kHz (inaudible), 8-bit duty = amplitude. The frequency
// field is ignored: an ERM's frequency follows its voltage.
static void driver_begin() {
    for (int c = 0; c < GLOVE_CHANNELS; c++) ledcAttach(PINS[c], 20000, 8);
}
static void driver_apply(int c, uint16_t f_dHz, uint8_t a) {
    (void)f_dHz;
    ledcWrite(PINS[c], a);
}
static void driver_tick() {}

#elif defined(GLOVE_DRIVER_LRA)
#include <Wire.h>
static const uint8_t ACTUATOR = GLOVE_ACT_LRA;
static const uint16_t MAX_FREQ_DHZ = 0;  // the frequency is ignored: nothing to refuse
static const uint8_t TCA9548A = 0x70, DRV2605L = 0x5A;
// DRV2605L registers (datasheet SLOS854): MODE, RTP input, library, feedback, control 3.
static const uint8_t R_MODE = 0x01, R_RTP = 0x02, R_LIB = 0x03, R_FEEDBACK = 0x1A,
                     R_CONTROL3 = 0x1D;
static void mux_select(int c) {
    Wire.beginTransmission(TCA9548A);
    Wire.write((uint8_t)(1u << c));
    Wire.endTransmission();
}
static void drv_write(uint8_t reg, uint8_t val) {
    Wire.beginTransmission(DRV2605L);
    Wire.write(reg);
    Wire.write(val);
    Wire.endTransmission();
}
static void driver_begin() {
    Wire.begin();
    Wire.setClock(400000);
    for (int c = 0; c < GLOVE_CHANNELS; c++) {
        mux_select(c);
        drv_write(R_MODE, 0x00);       // leave standby, internal trigger
        drv_write(R_FEEDBACK, 0xB6);   // N_ERM_LRA = 1 (LRA), default brake/loop gain
        drv_write(R_LIB, 0x06);        // LRA library
        drv_write(R_CONTROL3, 0xA8);   // unsigned RTP data, LRA closed loop (auto-resonance)
        drv_write(R_RTP, 0x00);
        drv_write(R_MODE, 0x05);       // real-time playback
    }
}
static uint8_t lra_last[GLOVE_CHANNELS];
static void driver_apply(int c, uint16_t f_dHz, uint8_t a) {
    (void)f_dHz;  // the DRV2605L tracks the LRA's resonance itself
    if (lra_last[c] == a) return;  // spare the I2C bus (6 channels at 1 kHz would saturate it)
    mux_select(c);
    drv_write(R_RTP, a);
    lra_last[c] = a;
}
static void driver_tick() {}

#elif defined(GLOVE_DRIVER_VOICECOIL)
static const uint8_t ACTUATOR = GLOVE_ACT_VOICE_COIL;
static const uint16_t MAX_FREQ_DHZ = 10000;  // 1000.0 Hz: far below the DDS's 5 kHz Nyquist
// A 156 kHz, 8-bit PWM carrier per channel; a 10 kHz timer interrupt updates each duty
// from a phase accumulator (DDS) so the RC low-pass (e.g. 1 kOhm / 10 nF, fc = 16 kHz)
// leaves a sine of the commanded frequency and amplitude for the audio amplifier.
static const uint32_t DDS_HZ = 10000;
static volatile uint32_t phase[GLOVE_CHANNELS], step_[GLOVE_CHANNELS];
static volatile uint8_t dds_amp[GLOVE_CHANNELS];
static int8_t sine[256];
static hw_timer_t *timer = nullptr;
static void IRAM_ATTR on_timer() {
    for (int c = 0; c < GLOVE_CHANNELS; c++) {
        phase[c] += step_[c];
        int32_t s = (int32_t)sine[phase[c] >> 24] * dds_amp[c] / 255;  // -127..127
        ledcWrite(PINS[c], (uint32_t)(128 + s));
    }
}
static void driver_begin() {
    for (int k = 0; k < 256; k++) sine[k] = (int8_t)lroundf(127.0f * sinf(6.2831853f * k / 256));
    for (int c = 0; c < GLOVE_CHANNELS; c++) {
        ledcAttach(PINS[c], 156250, 8);
        ledcWrite(PINS[c], 128);  // mid-rail = silence after the coupling capacitor
    }
    timer = timerBegin(1000000);  // 1 MHz tick
    timerAttachInterrupt(timer, &on_timer);
    timerAlarm(timer, 1000000 / DDS_HZ, true, 0);
}
static void driver_apply(int c, uint16_t f_dHz, uint8_t a) {
    // step = f / DDS_HZ * 2^32, with f in 0.1 Hz.
    step_[c] = (uint32_t)(((uint64_t)f_dHz << 32) / (10ull * DDS_HZ));
    dds_amp[c] = a;
}
static void driver_tick() {}
#endif
// ---------------------------------------------------------------------------------------

static void board_apply(void *, const uint16_t *f_dHz, const uint8_t *a) {
    for (int c = 0; c < GLOVE_CHANNELS; c++) driver_apply(c, f_dHz[c], a[c]);
}

static size_t board_tx_space(void *) {
    int n = Serial.availableForWrite();
    return n > 0 ? (size_t)n : 0;
}

static void board_tx(void *, const uint8_t *data, size_t len) { Serial.write(data, len); }

void setup() {
    driver_begin();
    const glove_board_t board = {board_apply, board_tx_space, board_tx, nullptr};
    glove_core_init(&core, &board, ACTUATOR, MAX_FREQ_DHZ, millis());  // all motors off
    Serial.setRxBufferSize(1024);
    Serial.begin(BAUD);
}

void loop() {
    while (Serial.available() > 0) glove_core_rx(&core, (uint8_t)Serial.read(), millis(), micros());
    glove_core_tick(&core, millis());
    driver_tick();
}
