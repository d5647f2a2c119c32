// Host stand-in for the Arduino Wire (I2C) API; see Arduino.h.
#pragma once
#include <stdint.h>
struct TwoWire {
    void begin() {}
    void setClock(uint32_t) {}
    void beginTransmission(uint8_t) {}
    size_t write(uint8_t) { return 1; }
    uint8_t endTransmission() { return 0; }
};
extern TwoWire Wire;
