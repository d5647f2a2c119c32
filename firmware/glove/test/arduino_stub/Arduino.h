// Minimal host stand-ins for the Arduino-ESP32 API used by glove.ino, so the sketch can be
// syntax- and type-checked with the host's g++ (test_firmware_codec.py). Not a simulator.
#pragma once
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#define IRAM_ATTR
struct HardwareSerial {
    void begin(uint32_t) {}
    void setRxBufferSize(size_t) {}
    int available() { return 0; }
    int read() { return -1; }
    int availableForWrite() { return 64; }
    size_t write(const uint8_t *, size_t n) { return n; }
};
extern HardwareSerial Serial;
uint32_t millis();
uint32_t micros();
bool ledcAttach(uint8_t pin, uint32_t freq, uint8_t resolution);
bool ledcWrite(uint8_t pin, uint32_t duty);
struct hw_timer_t;
hw_timer_t *timerBegin(uint32_t frequency);
void timerAttachInterrupt(hw_timer_t *, void (*)());
void timerAlarm(hw_timer_t *, uint64_t, bool, uint64_t);
