"""videodex.retarget"""
