/* Board support interface: what the portable controller core needs from a board.
 *
 * The core (the MPC kernel, the exported controller, the PIL protocol) includes only this
 * header; one hal_*.c implements it per board:
 *   hal_qemu.c                QEMU netduinoplus2 (STM32F405): semihosting, USART1, TIM2
 *   hal_stm32f4_discovery.c   the cube's STM32F4-Discovery (sketch, NOT TESTED ON HARDWARE)
 * Units: time in microseconds, currents in amperes, rates in rad/s, accelerations in
 * m/s^2, encoder positions in counts.
 */
#ifndef CUBEX_HAL_H
#define CUBEX_HAL_H

#include <stddef.h>
#include <stdint.h>

/* Number of reaction wheels / motor channels (the corner uses three, the edge one). */
#define HAL_MOTORS 3

/* One IMU sample (MPU-9250 on the cube), body frame. */
typedef struct {
    float gyro_rad_s[3];
    float accel_m_s2[3];
} hal_imu_sample;

/* Bring up clocks, the timer, the serial port and (on hardware) the peripherals. */
void hal_init(void);

/* Microseconds since hal_init (wraps after 2^32 us, 71.6 min). */
uint32_t hal_time_us(void);

/* A free-running counter for benchmarks: QEMU (-icount shift=0): instructions executed;
 * hardware: DWT CYCCNT core cycles.  hal_counter_unit() names the unit. */
uint32_t hal_counter(void);
const char *hal_counter_unit(void);

/* Serial link to the host (the PIL protocol).  read: non-blocking, copies up to `max`
 * received bytes and returns how many (0 when none is waiting); write: blocks until all
 * `len` bytes are handed to the transmitter. */
size_t hal_serial_read(uint8_t *buf, size_t max);
void hal_serial_write(const uint8_t *buf, size_t len);

/* Motor current set-points (A), one per channel; n <= HAL_MOTORS.  Values are clamped
 * to the driver's +-4 A range (ESCON 36/3 configuration of the cube). */
void hal_motor_set_current(const float *amps, int n);

/* Latest IMU sample; returns 0 on success, negative on a bus error. */
int hal_imu_read(hal_imu_sample *sample);

/* Wheel encoder positions (counts, signed, wrapping), n <= HAL_MOTORS; returns 0 on
 * success. */
int hal_encoder_read(int32_t *counts, int n);

/* Debug text (QEMU: semihosting console; hardware: nothing, or an ITM port). */
void hal_debug_print(const char *text);

/* End the program with a status (QEMU: the emulator's exit code; hardware: motors to
 * zero current, then halt). */
void hal_exit(int code) __attribute__((noreturn));

#endif
