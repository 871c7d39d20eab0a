"""What every node of the FSM suite shares, so that the nodes stay thin.

- `entry`: the console-script shim (SIGINT/SIGTERM handled from the first line);
- `spin`: create a node, spin it, leave cleanly with exit code 0;
- `declare`: parameters declared from `fsm_msgs_py.paramspec` specs, validated on set;
- `diagnostics`, `timing`: `/diagnostics` and loop statistics;
- `qos`: the contract's QoS table as rclpy profiles;
- `lossless`: the start-up and stop protocol that keeps every sample (graph gate,
  subscriber wait, acknowledgement wait).

This package imports rclpy; the packages below it (the contract and the cores) do not.
Importing `fsm_runtime` itself is cheap (the shim runs before anything heavy).
"""
