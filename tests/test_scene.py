

def test_almost_no_motion_is_not_refused() -> None:
    # the reference view itself, with noise: |t/d| at the noise floor, the normal is noise
    rng = np.random.default_rng(5)
    n = np.array([0.0, 0.0, 1.0])
    for _ in range(20):
        H = np.eye(3) + rng.normal(0.0, 2e-4, (3, 3))
        dec = decompose_homography(H, _rays(n), normal=n)
        assert _angle_deg(dec.R) < 0.1
        assert np.linalg.norm(dec.t_over_d) < 0.01
