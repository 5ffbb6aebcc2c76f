"""videodex.geometry"""
