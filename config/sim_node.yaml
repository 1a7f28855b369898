# Parameters of the live estimation node (ros2 run phrii_sim_node sim_node
#   --ros-args --params-file config/sim_node.yaml). Each is declared once, with its
# description, unit and range, in phrii_sim_node/sim_node.py (PARAMS); SI units.
sim_node:
  ros__parameters:
    model_config: ''              # network YAML; '' = the shipped config/maestro_index.yaml
    dorsum_map: ''                # stiffness map (phrii-indentation) calibrating the dorsal tissue
    mode: quasi_static            # quasi_static | dynamic
    mcp_joint: index_mcp          # JointState name whose effort is the MCP torque [N m]
    torque_input: mcp_torque      # model input driven by that torque
    max_torque: 1.0               # [N m] larger |torque| gives an invalid estimate
    max_tension: 200.0            # [N] largest plausible strap tension
    max_rotation_deg: 30.0        # [deg] attachment rotated further: not held, invalid estimate
    tension_timeout: 0.5          # [s] strap tension older than this (node clock) is stale
    torque_timeout: 0.5           # [s] torque input older than this (node clock) is stale
    max_stamp_lead: 1.0           # [s] input stamped further ahead of the node clock: rejected
    frame_id: metacarpal          # frame of the pressure map and markers
    attachment: metacarpal_plate  # attachment whose pose is published
    diagnostics_period: 1.0       # [s]
    pressure_color_max: 150000.0  # [Pa] pressure drawn red
    marker_period: 0.033          # [s] shortest interval between marker arrays (0: every estimate)
    pressure_map_period: 0.0      # [s] of input stamps between pressure maps (0: every estimate)
    pose_period: 0.0              # [s] of input stamps between attachment poses and TF (0: every estimate)
    input_depth: 10               # queue depth of the input subscriptions
    max_backlog: 3                # torque inputs waiting that are still solved in order; more: the newest
    ack_inputs: false             # answer tensions and /clock on /phrii/input_ack, clock_ack (lockstep)
    uncertainty: priors,effects,map,inputs  # sources of the estimates' standard deviations ('' off)
    torque_std: 0.0               # [N m] MCP torque input noise (inputs source)
    tension_std: 0.0              # [N] strap tension sensor noise (inputs source)
