# Defaults of atomvla_ros.policy_node: asynchronous policy inference -> /atomvla/action_chunk.
policy_node:
  ros__parameters:
    # Checkpoint directory (config.json + model.safetensors + normalisation stats). Required.
    checkpoint: ""
    # Or a policy server in openpi's protocol (`atomvla serve` on a GPU host): ws://HOST:8000. Set,
    # it replaces checkpoint/device/dtype/torch_threads; the server's metadata gives cameras and sizes.
    policy_server: ""
    device: cpu            # cpu | cuda | cuda:N
    dtype: float32         # float32 | bfloat16 (bfloat16 wants a GPU)
    # CPU threads for inference; 0 = torch's default (all cores). On a small shared CPU running the
    # whole stack, 1 thread avoids oversubscription (measured: tiny model 17 ms vs 1.6 s under load).
    torch_threads: 1
    num_steps: 0           # K Euler steps; 0 = the checkpoint's flow.num_steps
    # Chunk timing: step i of a chunk is at (observation stamp + i / policy_rate_hz).
    policy_rate_hz: 15.0
    # Scheduling (atomvla_core.runtime.inference_scheduler): start the next inference so its chunk
    # lands before the current one runs out, given the measured latency; never more often than
    # every min_steps_between steps; keep margin_s in hand.
    # min_steps_between only bounds the rate; the deadline (chunk end - latency - margin) decides:
    # with 1 the next inference may start as soon as a late, old-framed chunk needs it.
    min_steps_between: 1
    margin_s: 0.05
    initial_latency_s: 0.3
    scheduler_period_s: 0.005
    # Start on a fresh frame: when a camera set arrives within this long before the deadline, start
    # the inference on it at once instead of waiting for the deadline and using a set up to one
    # camera period old. One camera period (1 / 15 Hz = 0.067) catches every set; 0 = start only at
    # the deadline. Off by default, because it did not raise success: in `eval ros` (seeds
    # 1000-1019, rtf 0.5, 2 cores) 0.067 cut camera-to-chunk p50 from 106 to 56 ms (frame age at the
    # start 50 -> 14 ms) yet scored 16/20 against the default's 19/20 (4 seeds lost, 1 gained:
    # McNemar p = 0.38, not significant; all 4 timed out while placing). Open question.
    fresh_frame_lead_s: 0.0
    # Inputs: cameras (camera_node's names), staleness limits.
    cameras: [head, wrist_left, wrist_right]
    max_frame_age_s: 0.5
    max_state_age_s: 0.2
    # Instruction used until one arrives on /atomvla/instruction ("" = wait for the topic).
    instruction: ""
    diagnostics_period_s: 1.0
