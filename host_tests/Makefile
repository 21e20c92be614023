# Unity tests of the firmware runtime (dob_fixed.h, dob_link.c).  make test UNITY_DIR=... [SAN=1]
CC ?= gcc
FW = ../firmware
WARN = -std=c99 -Wall -Wextra -Werror -pedantic
ifeq ($(SAN),1)
CFLAGS = -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all
OUT = build/test_dob_fixed_san
else
CFLAGS = -O2
OUT = build/test_dob_fixed
endif
.PHONY: test clean
test: $(OUT)
	./$(OUT)
$(OUT): test_dob_fixed.c m0_mac.c $(FW)/dob_link.c $(FW)/*.h
	@test -n "$(UNITY_DIR)" || (echo "set UNITY_DIR" >&2; exit 2)
	@mkdir -p build
	$(CC) $(WARN) $(CFLAGS) -I$(FW) -I$(UNITY_DIR) test_dob_fixed.c m0_mac.c $(FW)/dob_link.c $(UNITY_DIR)/unity.c -o $@
clean:
	rm -rf build
