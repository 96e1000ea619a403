# Synchronous comparison mode: the sim bridge steps only on the action for the current
# observation (lockstep), and every `sync_every` steps the policy waits for a latent planned
# from that very observation. Sim time stands still while anyone waits, so neither the sim nor
# the policy runs ahead of the planner. Load after lcb.yaml:
#   ros2 launch lcb_ros lcb.launch.py sync:=true
/**:
  ros__parameters:
    use_sim_time: true

/**/sim_bridge:
  ros__parameters:
    lockstep: true

/**/policy:
  ros__parameters:
    sync_every: 40              # must equal the planner's replan_every

/**/planner:
  ros__parameters:
    replan_every: 40
