/* Host mock of avr/wdt.h */
#ifndef MOCK_WDT_H
#define MOCK_WDT_H
#define WDTO_250MS 4
extern int mock_wdt_enabled;
extern unsigned long mock_wdt_resets;
static inline void wdt_enable(int t) { (void)t; mock_wdt_enabled = 1; }
static inline void wdt_disable(void) { mock_wdt_enabled = 0; }
static inline void wdt_reset(void) { mock_wdt_resets++; }
#endif
