# §IV-C and §V: the UAV's body-fixed camera.
_target_: ipp.sensors.Camera
pitch_deg: 15.0
fov_h_deg: 60.0
fov_v_deg: 60.0
min_range: 2.0
max_range: 8.0
max_incidence_deg: 70.0
frequency: 0.2
noise_a: 0.05
noise_b: 0.2
occlusion: true
noise_sim: paper        # simulated noise std: paper = √variance (§IV-C); authors = the variance (their code); R = variance
