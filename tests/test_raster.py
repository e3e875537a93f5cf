"""The picture's tape edge lines (tapeplan.render.raster.segment_quads): quads of the line's width
round each segment, drawn among the triangles."""

import numpy as np
import pytest

from tapeplan.render.raster import segment_quads


def test_segment_quads_are_as_wide_as_asked():
    seg = np.array([[[0.0, 0.0], [10.0, 0.0]], [[1.0, 1.0], [1.0, 4.0]]])
    quads = segment_quads(seg, 0.25)
    assert quads.shape == (4, 3, 2)
    a = quads[:, 1] - quads[:, 0]
    b = quads[:, 2] - quads[:, 0]
    area = 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    assert area[:2].sum() == pytest.approx(10.0 * 0.5) and area[2:].sum() == pytest.approx(3.0 * 0.5)
    # the first quad's corners are the segment's ends moved 0.25 across it
    corners = np.unique(quads[:2].reshape(-1, 2), axis=0)
    assert np.allclose(corners, [[0, -0.25], [0, 0.25], [10, -0.25], [10, 0.25]])
