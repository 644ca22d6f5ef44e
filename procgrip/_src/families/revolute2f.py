NAME = "revolute_2f"
def sample_params(rng): raise NotImplementedError
def build_gripper(name, params, seed): raise NotImplementedError
