"""langvideo: LSS, LocVLM, MVU and LangToMo as one reproducible pipeline."""
