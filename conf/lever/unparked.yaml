# @package _global_
# Ours: a terminal penalty, charged once when an episode times out without parking (about
# ten moving chunks' cost); in the reward only.
reward:
  unparked_penalty: 1.0
