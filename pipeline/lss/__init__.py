"""Language-based Self-Supervision (thesis chapter 3): concept distillation, the uniform prior and concept
alignment in language-defined concept spaces, adapting an image tower to video with no video labels."""
