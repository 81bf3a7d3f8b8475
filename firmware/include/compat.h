/* Portability shim: the firmware modules that hold pure logic (proto, qlearn, explore, fixmath, policy
 * stream code) are also compiled with gcc on the host for the tests (tests/host/). SDCC-only storage
 * keywords are hidden behind these macros; on the host they vanish. */
#ifndef COMPAT_H
#define COMPAT_H

#include <stdint.h>

#ifdef __SDCC
#define XDATA __xdata
#define CODE __code
#define DATA __data
#define IDATA __idata
#define AT(addr) __at(addr)
#else
#define XDATA
#define CODE const
#define DATA
#define IDATA
#define AT(addr)
#endif

#endif
