# Defaults of atomvla_ros.subtask_monitor_node: the subtask plan for the current instruction and
# its progress from robot signals (atomvla_core.subtasks.plan / progress).
subtask_monitor_node:
  ros__parameters:
    # Plan sources, tried in this order: plan_file (YAML/JSON, see atomvla_core.subtasks.plan),
    # the LLM planner (when llm_base_url is set; OpenAI-compatible; key from ATOMVLA_LLM_API_KEY or
    # OPENAI_API_KEY), rule-based templates for common instruction forms.
    plan_file: ""
    llm_base_url: ""
    llm_model: gpt-4o
    use_templates: true
    # The policy checkpoint whose trained subtask plans (config.json training_data.plans) the
    # planner maps any wording onto; LLM and template plans with other steps are not taken, so the
    # policy never gets subtask text it was not trained on. "": no trained plans known (templates).
    checkpoint: ""
    # Progress rules (gripper measured 0..100; joint speed = 2-norm over one arm's 6 joints).
    gripper_closed_below: 85.0
    gripper_open_above: 92.0
    grasp_hold_s: 0.5
    # "Pick up" ends once the hand holding the object has risen this far above where it was at the
    # grasp (the hands' heights by FK of the arm feedback; the expert lifts 15 cm and its labels
    # end "Pick up" at the top; < 0: use only the clock below) ...
    pick_lift_m: 0.10
    # ... or, while no arm positions have arrived, this long after the grasp is detected. 0: at the grasp.
    pick_lift_s: 2.0
    release_hold_s: 0.3
    # A drop during "Place" (the gripper closes on nothing, or opens less than place_min_travel_m
    # from where the object was lifted) goes back to "Pick up" so the policy picks it again.
    retry_on_drop: true
    place_min_travel_m: 0.05
    joint_move_speed: 0.2
    joint_settle_speed: 0.05
    settle_s: 0.5
    # "Open/Close the <object>" ends once a gripper that closed during it (on the handle) has been
    # open again for release_hold_s; false: when the arm settles, like "Move arm to"
    open_close_by_grasp: true
    subtask_timeout_s: 30.0   # <= 0: no timeout
    on_timeout: advance       # advance | flag
    update_rate_hz: 50.0
    diagnostics_period_s: 1.0
