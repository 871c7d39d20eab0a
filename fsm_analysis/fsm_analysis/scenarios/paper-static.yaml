# The paper's static experiment (Figure 9, Table 2): paper-vibration without the vibration.
base: paper-vibration
name: paper-static
description: >
  The paper-vibration set-up with the vibration table off: the error is the sensor noise
  through the loop (Table 2, Figure 9).
condition: static
vibration: null
