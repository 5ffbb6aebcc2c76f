"""videodex.video"""
