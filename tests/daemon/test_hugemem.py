import numpy as np

from gaitsync import hugemem


def test_small_and_huge_arrays_are_writable_contiguous_and_shaped():
    small = hugemem.empty((3, 4), np.float64)
    big = hugemem.empty((hugemem.HUGE_MIN_BYTES // 8 + 5,), "<u8")
    for a, shape in ((small, (3, 4)), (big, (hugemem.HUGE_MIN_BYTES // 8 + 5,))):
        assert a.shape == shape and a.flags.c_contiguous and a.flags.writeable
    big[:] = np.arange(len(big))
    assert big[-1] == len(big) - 1 and big.sum() == len(big) * (len(big) - 1) // 2
