# @package _global_
# The default scale: the paper's loop (10 x 320 queries, D0 of 2800) with the defaults of each group.
experiment: default
