// Anchor translation unit for the light precompiled header.
