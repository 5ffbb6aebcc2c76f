"""videodex.synth"""
