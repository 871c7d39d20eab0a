# diagnostic_aggregator analysers for the suite (ros2 run diagnostic_aggregator aggregator_node
# --ros-args --params-file this.yaml). Every node's status is named by its fully qualified
# node name and carries the device it speaks for as hardware_id (fsm_runtime.diagnostics):
#   /fsm/controller   hardware_id fsm_mirror       (the loop: watchdog, faults, timing)
#   /fsm/plant_sim    hardware_id fsm_mirror_sim   (simulation only)
#   /fsm/vibration    hardware_id vibration_table
#   /fsm/analysis     hardware_id fsm_recorder     (bag, losses, live error RMS)
#   /fsm/replay       hardware_id fsm_player
# They are grouped under FSM/Loop, FSM/Simulation and FSM/Recording (a group is an error
# when one of its nodes is, or stale after `timeout` without a status). Under another
# namespace, replace /fsm/ below. Not run here (diagnostic_aggregator is not installable
# on this machine): the names and ids it matches are tested (tests/fsm_bringup/test_foxglove.py).
analyzers:
  ros__parameters:
    path: FSM
    loop:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Loop
      startswith: ['/fsm/controller']
      timeout: 5.0
    simulation:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Simulation
      startswith: ['/fsm/plant_sim', '/fsm/vibration']
      timeout: 5.0
    recording:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Recording
      startswith: ['/fsm/analysis', '/fsm/replay']
      timeout: 5.0
