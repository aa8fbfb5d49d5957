# Builds the C posture plugin against the committed ABI header.
CC ?= cc
CFLAGS ?= -O2 -Wall -Wextra -std=c11
ABI_INCLUDE ?= ../../core/abi/include

libposture_c.so: posture.c $(ABI_INCLUDE)/priostack_abi.h
	$(CC) $(CFLAGS) -shared -fPIC -I$(ABI_INCLUDE) -o $@ posture.c -lm

clean:
	rm -f libposture_c.so
.PHONY: clean
