"""Replay a trained policy (or the plain CPG): the checkout's entry point to hexwarp.tools.play (same options).

    python play.py --task hexapod_flat                      # newest run, newest checkpoint
    python play.py --task hexapod_flat_cpg                   # plain CPG, no checkpoint needed
    python play.py --task hexapod_flat --video --export      # MP4, plots, exported/controller.onnx

`hexwarp play ...` does the same from any directory; `python play.py --help` lists the options.
"""

from hexwarp.tools.play import cli

if __name__ == "__main__":
    cli(prog="play.py")
