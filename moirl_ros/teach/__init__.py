"""Teaching in the browser: the page (viser), the teaching cycle, the weights console.

``moirl_ros.nodes.teach_ui`` wires these to ROS; ``moirl teach`` starts the whole loop.
Design: docs/teaching.md.
"""
