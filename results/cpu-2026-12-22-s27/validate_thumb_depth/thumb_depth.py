"""validate with antipodal.THUMB_DEPTH overridden: python thumb_depth.py LO HI -- <validate args>"""
import sys
from gxjax._src import antipodal
antipodal.THUMB_DEPTH = (float(sys.argv[1]), float(sys.argv[2]))
from experiments.validate import main
main(sys.argv[4:])
