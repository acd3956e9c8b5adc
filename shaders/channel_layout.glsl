// Where element (c, pix) of an item with `plane` pixels per channel lies, in floats from the
// item's start: planar [c][pix], or packed [c / 4][pix][4] (ops::ChannelLayout::Packed4).
int channel_index(int c, int pix, int plane, bool packed) {
  return packed ? ((c >> 2) * plane + pix) * 4 + (c & 3) : c * plane + pix;
}
