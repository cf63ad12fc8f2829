/* hal.h for QEMU's netduinoplus2 machine (STM32F405 SoC model, QEMU >= 5.2).
 *
 * What QEMU models and this file uses (hw/arm/stm32f405_soc.c, QEMU 7.2):
 *   USART1 at 0x40011000 is wired to the first -serial chardev (serial_hd(0)); its model
 *     (hw/char/stm32f2xx_usart.c) has SR (TXE bit 7, TC bit 6, RXNE bit 5), DR and CR1
 *     (UE bit 13, TE bit 3, RE bit 2); a byte written to DR is sent at once.
 *   TIM2 and TIM5 (32-bit) at 0x40000000 / 0x40000C00 (hw/timer/stm32f2xx_timer.c): the
 *     counter advances at 1 GHz of QEMU's virtual clock divided by PSC + 1.  With
 *     `-icount shift=0` every guest instruction advances the virtual clock by exactly 1 ns,
 *     so TIM2 at PSC = 0 counts instructions (hal_counter); TIM5 at PSC = 999 gives us.
 *   RCC is an unimplemented device (writes ignored), so no clock enabling is needed.
 * Debug text and exit go through ARM semihosting (semihost.c); QEMU prints the text on
 * its stderr.  Motors, IMU and encoders do not exist on this board: the set-points are
 * stored and the sensors read as zero (the PIL firmware gets its sensors over serial).
 */
#include "hal.h"
#include "semihost.h"

#define REG32(addr) (*(volatile uint32_t *)(addr))

#define TIM2_BASE 0x40000000u
#define TIM5_BASE 0x40000C00u
#define TIM_CR1 0x00u
#define TIM_EGR 0x14u
#define TIM_CNT 0x24u
#define TIM_PSC 0x28u
#define TIM_ARR 0x2Cu
#define TIM_CR1_CEN 0x1u
#define TIM_EGR_UG 0x1u

#define USART1_BASE 0x40011000u
#define USART_SR 0x00u
#define USART_DR 0x04u
#define USART_BRR 0x08u
#define USART_CR1 0x0Cu
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TXE (1u << 7)
#define USART_CR1_UE (1u << 13)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RE (1u << 2)
/* 115200 baud from PCLK2 = 84 MHz (RM0090 30.3.4): 84e6 / 115200 = 729.17 -> 0x2D9;
 * QEMU ignores BRR, a real F405 with this clock tree would not. */
#define USART_BRR_115200_AT_84MHZ 0x2D9u

static float motor_setpoint_a[HAL_MOTORS];

static void timer_start(uint32_t base, uint32_t prescaler)
{
    REG32(base + TIM_CR1) = 0u;
    REG32(base + TIM_PSC) = prescaler;
    REG32(base + TIM_ARR) = 0xFFFFFFFFu; /* free-running over the full 32 bits */
    REG32(base + TIM_EGR) = TIM_EGR_UG;  /* load PSC/ARR now */
    REG32(base + TIM_CR1) = TIM_CR1_CEN;
}

void hal_init(void)
{
    timer_start(TIM2_BASE, 0u);   /* 1 count per ns = per instruction with icount 0 */
    timer_start(TIM5_BASE, 999u); /* 1 count per us */
    REG32(USART1_BASE + USART_BRR) = USART_BRR_115200_AT_84MHZ;
    REG32(USART1_BASE + USART_CR1) = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE;
    for (int i = 0; i < HAL_MOTORS; ++i) {
        motor_setpoint_a[i] = 0.0f;
    }
}

uint32_t hal_time_us(void)
{
    return REG32(TIM5_BASE + TIM_CNT);
}

uint32_t hal_counter(void)
{
    return REG32(TIM2_BASE + TIM_CNT);
}

const char *hal_counter_unit(void)
{
    return "instructions";
}

size_t hal_serial_read(uint8_t *buf, size_t max)
{
    size_t n = 0;
    while (n < max && (REG32(USART1_BASE + USART_SR) & USART_SR_RXNE) != 0u) {
        buf[n++] = (uint8_t)REG32(USART1_BASE + USART_DR); /* reading DR clears RXNE */
    }
    return n;
}

void hal_serial_write(const uint8_t *buf, size_t len)
{
    for (size_t i = 0; i < len; ++i) {
        while ((REG32(USART1_BASE + USART_SR) & USART_SR_TXE) == 0u) {
        }
        REG32(USART1_BASE + USART_DR) = buf[i];
    }
}

void hal_motor_set_current(const float *amps, int n)
{
    for (int i = 0; i < n && i < HAL_MOTORS; ++i) {
        float a = amps[i];
        motor_setpoint_a[i] = a > 4.0f ? 4.0f : (a < -4.0f ? -4.0f : a);
    }
}

int hal_imu_read(hal_imu_sample *sample)
{
    for (int i = 0; i < 3; ++i) {
        sample->gyro_rad_s[i] = 0.0f;
        sample->accel_m_s2[i] = 0.0f;
    }
    return 0;
}

int hal_encoder_read(int32_t *counts, int n)
{
    for (int i = 0; i < n && i < HAL_MOTORS; ++i) {
        counts[i] = 0;
    }
    return 0;
}

void hal_debug_print(const char *text)
{
    semihost_write0(text);
}

void hal_exit(int code)
{
    semihost_exit(code);
}
