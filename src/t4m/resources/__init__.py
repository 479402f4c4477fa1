"""Data files shipped with t4m (SMNet reference splits and whole-floor map geometry).

``envs_splits.json`` and ``semmap_GT_info.json`` are unchanged copies from Semantic MapNet (Cartillier et
al., https://github.com/vincentcartillier/Semantic-MapNet, BSD licence); see THIRD_PARTY_NOTICES.md.
"""
