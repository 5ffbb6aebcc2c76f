"""videodex.perception: hands in video frames.

keypoints   HandCandidate / HandTrack types, quality flags, the track npz format
detectors   the detector interface and its registry (`DetectorKind`)
mediapipe_hands / imported / synthetic   the backends
filters     acting-hand selection, outlier rejection, gap filling, low-pass
detect      `detect(video, out_npz, render=None)`: a video -> a track (+ overlay mp4)
overlay     drawing the skeleton on a frame
"""
