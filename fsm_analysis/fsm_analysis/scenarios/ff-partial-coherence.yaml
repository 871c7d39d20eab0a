base: paper-vibration
name: ff-partial-coherence
description: >
  paper-vibration where part of the disturbance is not seen by the accelerometer: the base
  also rotates (an independent angular acceleration of the same spectrum, 1 rad/s^2 per
  m/s^2), and the rotation couples into the mirror with a third of the linear coupling.
  The accelerometer (linear) then sees 90 % of the disturbance power: coherence 0.90, flat
  over frequency, so the unseen 10 % bounds every feedforward.
plant:
  rotation_coupling: [0.0007848, 0.0007848]  # k / 3 [V/(rad/s^2)]: (k/3)^2/k^2 = 1/9 unseen
  disturbance_hold: linear
vibration:
  rotation_scale: 1.0
rules:
  rotation_coupling: a third of the coupling, so that the coherence is k^2/(k^2 + (k/3)^2) = 0.90
