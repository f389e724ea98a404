"""Peer policies, trained by their own project's trainer, served in openpi's protocol so `atomvla eval
sim --server` scores them in the same closed loop as ours (issue 27's R0).

lerobot_server.py  a LeRobot checkpoint (`lerobot-train`'s pretrained_model/) behind atomvla_core.serve;
                   runs in LeRobot's own venv (`make lerobot-venv`: .venv/lerobot)
"""
