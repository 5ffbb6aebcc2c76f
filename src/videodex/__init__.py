"""VideoDex: learning dexterity from internet videos.

Stages (one sub-package each, data flows one way):
video -> perception -> retarget (geometry, robots) -> data -> policy; sim and deploy score and run
policies; synth renders a ground-truth human-video world; experiments wires them together.
"""

__version__ = "0.1.0"
