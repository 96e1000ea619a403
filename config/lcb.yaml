# Parameters of the three lcb_ros nodes (asynchronous two-rate mode, as in the paper's
# Language-Table evaluation). Used by launch/lcb.launch.py; with ros2 run:
#   ros2 run lcb_ros policy_node --ros-args --params-file $(ros2 pkg prefix lcb_ros)/share/lcb_ros/config/lcb.yaml
# `/**/NAME:` matches node NAME in any namespace; `/**:` applies to every node.
/**:
  ros__parameters:
    use_sim_time: true          # sim_bridge_node publishes /clock; everyone (itself too) follows it

/**/sim_bridge:
  ros__parameters:
    real_time_factor: 1.0       # sim seconds per wall second; raise it to evaluate faster
    lockstep: false             # true: step only on the action answering the current observation
    family: block_to_block      # episode started at launch (autostart)
    seed: 0
    autostart: true
    num_blocks: 8
    image_width: 320            # 320x180 rgb8 = 172,800 B, below Fast DDS's 512 KiB shm segment
    image_height: 180
    max_steps: 200

/**/policy:
  ros__parameters:
    checkpoint: ""              # "" = the shipped default (lcb_ros/checkpoints/default/policy)
    rate_hz: 10.0               # ROS time
    latent_timeout: 10.0        # ROS seconds; older latent -> hold (zero motion)
    sync_every: 0               # 0 = async
    latent_deadline: 10.0       # wall seconds of planner silence counted as a missed deadline
    image_width: 320
    image_height: 180
    trace: true                 # frozen TorchScript trace of the network; false = eager (benchmarks/policy_latency.py)

/**/planner:
  ros__parameters:
    checkpoint: ""              # "" = the shipped default (lcb_ros/checkpoints/default/planner)
    instruction: ""             # "" = take it from the instruction topic
    prompt_template: "Can you {instruction}?"
    mode: short                 # short | full (explain, then <ACT>)
    replan_every: 40            # environment steps (the paper's Language-Table setting)
    replan_on_goal: false       # true = also re-plan when policy/goal_reached names the newest latent
    latent_deadline: 10.0
    image_width: 320
    image_height: 180
