# Example: render the disturbance-rejection clips headless on a stock GitHub runner
# and keep them as artifacts. Same commands as .ci/run (make ci-render).
name: render
on: [push, workflow_dispatch]
jobs:
  clips:
    runs-on: ubuntu-latest
    env:
      # The CPU build of the pinned torch (constraints.txt), not the multi-GB CUDA one.
      PIP_EXTRA_INDEX_URL: https://download.pytorch.org/whl/cpu
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Off-screen GL (EGL through Mesa, and OSMesa)
        run: sudo apt-get update && sudo apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6
      - name: Render and check the clips
        run: make ci-render
      - uses: actions/upload-artifact@v4
        with:
          name: clips
          path: results/ci/*.mp4
