"""Scripted experts: keyframe motions (`motion`) and grasp poses (`grasp`); each task's expert
lives with the task (`SimTask.expert`)."""
