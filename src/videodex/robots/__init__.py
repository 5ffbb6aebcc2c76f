"""videodex.robots"""
