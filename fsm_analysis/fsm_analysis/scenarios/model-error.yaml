# Beyond the paper: section 3.2, point 3 -- the nominal model is never exactly the plant.
# The true mirror is 20 % stiffer in gain, 30 % less damped and has a structural mode at
# 900 Hz; the controllers keep the nominal model of equation (1) and their gains.
base: paper-vibration
name: model-error
description: >
  paper-vibration with a true plant that differs from the controllers' nominal model:
  +20 % gain, -30 % damping, +10 % stiffness and a 900 Hz structural resonance.
plant:
  gain_error: 0.2
  damping_error: -0.3
  stiffness_error: 0.1
  resonance_hz: [900.0]
  resonance_zeta: [0.02]
