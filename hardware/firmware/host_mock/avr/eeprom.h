/* Host mock of avr/eeprom.h: 1 KiB of EEPROM in RAM (erased: 0xFF), as on the ATmega328P */
#ifndef MOCK_EEPROM_H
#define MOCK_EEPROM_H
#include <stddef.h>
#include <stdint.h>
#include <string.h>
extern uint8_t mock_eeprom[1024];
extern unsigned long mock_eeprom_writes;
static inline void eeprom_read_block(void *dst, const void *src, size_t n)
{
    memcpy(dst, mock_eeprom + (size_t)(uintptr_t)src, n);
}
static inline void eeprom_update_block(const void *src, void *dst, size_t n)
{
    memcpy(mock_eeprom + (size_t)(uintptr_t)dst, src, n);
    mock_eeprom_writes++;
}
#endif
