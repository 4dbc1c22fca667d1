#!/usr/bin/env bash
# The exported C on real targets (issue 32): the streamed form of the DRV90L P = 512 pool
# (star export --pool ... --blob) on a bare-metal Cortex-M4 (QEMU mps2-an386, cut to 1 MB
# of flash and 64 KB of SRAM by mps2_an386.ld; the blob read from a host file by
# semihosting, standing in for external flash) and on aarch64 Linux (qemu-user), every
# output of every one of the 528 networks and every selection (random, evaluation-style
# and boundary targets) checked against star._core (cross_cases.py).
#
#   bash cpp/embedded/ci_cross.sh [BUILD_DIR]      (default build/cross; a venv with star)
#
# The toolchains and QEMU come from the distribution (Debian: gcc-arm-none-eabi,
# libnewlib-arm-none-eabi, qemu-system-arm, qemu-user, gcc-aarch64-linux-gnu,
# libc6-dev-arm64-cross): installed with apt-get where they are missing and apt-get can
# run (root, or CI set); otherwise the script says so and skips (exit 0).
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-build/cross}
start=$(date +%s)

need=(arm-none-eabi-gcc qemu-system-arm qemu-aarch64 aarch64-linux-gnu-gcc aarch64-linux-gnu-g++)
missing=()
for t in "${need[@]}"; do command -v "$t" >/dev/null || missing+=("$t"); done
if [ ${#missing[@]} -gt 0 ]; then
    if command -v apt-get >/dev/null && { [ "$(id -u)" = 0 ] || [ -n "${CI:-}" ]; }; then
        sudo=""; [ "$(id -u)" = 0 ] || sudo=sudo
        $sudo apt-get update -qq
        $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gcc-arm-none-eabi \
            libnewlib-arm-none-eabi qemu-system-arm qemu-user gcc-aarch64-linux-gnu \
            g++-aarch64-linux-gnu libc6-dev-arm64-cross >/dev/null
    else
        echo "ci_cross.sh: skipped: ${missing[*]} missing and apt-get unavailable (not root, not CI)"
        exit 0
    fi
fi

here=cpp/embedded
strict=(-std=c99 -O2 -Wall -Wextra -Wpedantic -Wfloat-equal -Wconversion -Werror)
python "$here/cross_cases.py" make drv90l-8KiB-fp32-ppo-P512 "$out" --per-key 4 --targets 3000

# Cortex-M4 (FPU, DSP extension), bare metal: the board's start-up, the driver, newlib with
# semihosting. Twice: the dual-MAC (SMLALD) inner loop the M4 gets by default, and the plain
# C loop (-DSTAR_NO_DSP, what a core without DSP runs); both must equal star._core.
m4=(-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard)
arm-none-eabi-gcc "${m4[@]}" -std=c99 -O2 -Wall -Wextra -Werror -c "$here/board_m4.c" \
    -DSTAR_BLOB='"pool.bin"' -DSTAR_CASES='"cases.bin"' -DSTAR_OUT='"out_m4.bin"' \
    -o "$out/board_m4.o"
for loop in dual-mac plain; do
    def=(); [ "$loop" = plain ] && def=(-DSTAR_NO_DSP)
    arm-none-eabi-gcc "${m4[@]}" "${strict[@]}" "${def[@]}" -ffunction-sections -fdata-sections \
        -I"$out" -Dmain=star_driver_main -c "$here/stream_driver.c" -o "$out/driver_m4.o"
    n_smlald=$(arm-none-eabi-objdump -d "$out/driver_m4.o" | grep -c smlald || true)
    if [ "$loop" = dual-mac ] && [ "$n_smlald" = 0 ]; then
        echo "ci_cross.sh: the Cortex-M4 build has no SMLALD: the dual-MAC loop is not used"
        exit 1
    fi
    arm-none-eabi-gcc "${m4[@]}" --specs=rdimon.specs -nostartfiles -T "$here/mps2_an386.ld" \
        -Wl,--gc-sections "$out/board_m4.o" "$out/driver_m4.o" -o "$out/driver_m4.elf"
    [ "$loop" = dual-mac ] && arm-none-eabi-size "$out/driver_m4.elf"
    rm -f "$out/out_m4.bin"
    (cd "$out" && timeout 120 qemu-system-arm -M mps2-an386 -nographic \
        -semihosting-config enable=on,target=native -kernel driver_m4.elf)
    echo "Cortex-M4, $loop inner loop (qemu-system-arm mps2-an386, 1 MB flash / 64 KB SRAM):"
    python "$here/cross_cases.py" check "$out" "$out/out_m4.bin"
done

# aarch64 Linux, static, under qemu-user.
aarch64-linux-gnu-gcc "${strict[@]}" -static -I"$out" "$here/stream_driver.c" \
    -o "$out/driver_aarch64"
(cd "$out" && timeout 120 qemu-aarch64 ./driver_aarch64 pool.bin cases.bin out_aarch64.bin)
echo "aarch64 (qemu-aarch64):"
python "$here/cross_cases.py" check "$out" "$out/out_aarch64.bin"
echo "ci_cross.sh: done in $(( $(date +%s) - start )) s"
